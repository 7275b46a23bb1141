//! The recorded fixtures under fixtures/frames: reproducible from `record_fixtures`, within the size
//! budget, and what they claim to be (the line stage recovers the truth; flow is valid on the textured
//! stretch and invalid on the textureless one).
//!
//! Regenerate them with `cargo test --test vision_fixtures -- --ignored write_fixtures`.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use agvd::clock::Time;
use agvd::sim::fixtures::{read_truth, record_fixtures};
use agvd::vision::{
    CameraModel, CameraParams, FlowParams, FlowTracker, Frame, GrayImage, LineDetector, LineParams,
    VanishingParams,
};

const FRAMES: u32 = 16;
/// The recorded corridor's width, metres.
const WIDTH_M: f64 = 2.0;
const INTERVAL_S: f64 = 0.2;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/frames")
}

fn cameras() -> [CameraParams; 2] {
    [CameraParams::default(), CameraParams::default().scaled(0.5)]
}

#[test]
#[ignore = "writes fixtures/frames; run explicitly to regenerate"]
fn write_fixtures() {
    for cam in cameras() {
        record_fixtures(&root(), &cam, FRAMES, INTERVAL_S).unwrap();
    }
}

fn dir_size(p: &Path) -> u64 {
    std::fs::read_dir(p)
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            if e.file_type().unwrap().is_dir() {
                dir_size(&e.path())
            } else {
                e.metadata().unwrap().len()
            }
        })
        .sum()
}

#[test]
fn fixtures_are_reproducible_and_small() {
    let total = dir_size(&root());
    println!("fixtures/frames: {:.1} MB", total as f64 / 1e6);
    assert!(total <= 20_000_000, "{total} bytes");
    let tmp = std::env::temp_dir().join(format!("agvd-fixtures-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    // The first two frames of each stretch at 320×240, regenerated, equal the committed ones.
    let cam = CameraParams::default().scaled(0.5);
    let dirs = record_fixtures(&tmp, &cam, 2, INTERVAL_S).unwrap();
    assert_eq!(dirs.len(), 3);
    for d in dirs {
        let committed = root().join("320x240").join(d.file_name().unwrap());
        let fresh = read_truth(&d).unwrap();
        let old = read_truth(&committed).unwrap();
        assert_eq!(old.len(), FRAMES as usize);
        assert_eq!(fresh[..], old[..2]);
        // Written by the csv crate, the file is the committed one line for line (header included).
        let text = |dir: &std::path::Path| std::fs::read_to_string(dir.join("truth.csv")).unwrap();
        let (fresh_text, old_text) = (text(&d), text(&committed));
        assert_eq!(
            fresh_text.lines().collect::<Vec<_>>(),
            old_text.lines().take(3).collect::<Vec<_>>()
        );
        for row in &fresh {
            assert_eq!(
                GrayImage::load(&d.join(&row.file)).unwrap(),
                GrayImage::load(&committed.join(&row.file)).unwrap(),
                "{}",
                row.file
            );
        }
    }
    std::fs::remove_dir_all(&tmp).unwrap();
}

fn frames(dir: &Path) -> Vec<(Frame, agvd::sim::fixtures::TruthRow)> {
    read_truth(dir)
        .unwrap()
        .into_iter()
        .map(|row| {
            let img = GrayImage::load(&dir.join(&row.file)).unwrap();
            (
                Frame {
                    seq: row.seq,
                    stamp: Time::from_secs_f64(row.t_s),
                    image: Arc::new(img),
                },
                row,
            )
        })
        .collect()
}

#[test]
fn fixtures_show_what_they_claim() {
    for cam in cameras() {
        let model = CameraModel::new(&cam).unwrap();
        let res = format!("{}x{}", cam.image_width_px, cam.image_height_px);
        for stretch in ["textured", "textureless", "door"] {
            let mut lines = LineDetector::new(
                &LineParams::default(),
                &VanishingParams::default(),
                &model,
                WIDTH_M,
            )
            .unwrap();
            let mut flow = FlowTracker::new(&FlowParams::default(), &model).unwrap();
            let (mut accurate, mut wrong, mut flow_valid) = (0, 0, 0);
            let seq = frames(&root().join(&res).join(stretch));
            for (f, truth) in &seq {
                if let Some(m) = lines.process(f).measurement {
                    // A heading alone counts as neither accurate nor wrong unless the heading is wrong.
                    let heading_ok = (m.heading_rad - truth.pose.theta).abs().to_degrees() < 0.5;
                    let ok = heading_ok
                        && m.lateral_offset_m()
                            .is_some_and(|x| (x - truth.x_tilde_m).abs() < 0.02);
                    if heading_ok && !ok && m.lines.is_none() {
                        continue;
                    }
                    if ok {
                        accurate += 1;
                    } else {
                        wrong += 1;
                    }
                }
                if flow.process(f).valid() {
                    flow_valid += 1;
                }
            }
            println!(
                "{res} {stretch}: lines accurate {accurate}/{}, wrong {wrong}; flow valid {flow_valid}/{}",
                seq.len(),
                seq.len() - 1
            );
            assert_eq!(wrong, 0, "{res} {stretch}");
            assert!(accurate * 100 >= 95 * seq.len(), "{res} {stretch}");
            match stretch {
                "textureless" => assert_eq!(flow_valid, 0, "{res} {stretch}"),
                _ => assert!(flow_valid + 1 >= seq.len(), "{res} {stretch}"),
            }
            if stretch == "door" {
                assert!(seq.iter().any(|(_, t)| t.seen[0] == "door"));
            }
        }
    }
}
