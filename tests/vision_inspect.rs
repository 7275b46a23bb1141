//! `inspect`: the JSON report and the annotated PNG, on a York Urban photograph (with its intrinsics as
//! `--focal` / `--center`), on rendered frames (one and two images), and on bad input.

use std::path::{Path, PathBuf};

use agvd::sim::{CorridorScene, Renderer};
use agvd::vision::{
    CameraModel, CameraParams, GrayImage, RobotPose, VisionError, VisionParams, inspect,
};

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("agvd-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn york_photo_with_its_intrinsics() {
    let dir = temp_dir("inspect-york");
    let img = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/york-urban/P1040811.jpg");
    let out = dir.join("annotated.png");
    // A hand-held photograph with the default configuration: the −5° pitch is only a prior.
    let params = VisionParams::default();
    let r = inspect(
        &img,
        None,
        &params,
        2.0,
        Some(674.92),
        Some([307.55, 251.45]),
        Some(&out),
    )
    .unwrap();
    let json = serde_json::to_value(&r).unwrap();
    println!("{json}");
    assert_eq!(json["heading_valid"], true);
    assert_eq!(json["vanishing_status"], "valid");
    let vp = &json["vanishing_point_px"];
    let (x, y) = (vp[0].as_f64().unwrap(), vp[1].as_f64().unwrap());
    assert!((x - 201.3).hypot(y - 222.2) < 10.0, "({x}, {y})");
    // The truth's row gives the pitch atan((222.2 − 251.45) / 674.92) = −2.48°; 10 px is 0.85°.
    let pitch = json["pitch_deg"].as_f64().unwrap();
    assert!((pitch + 2.48).abs() < 0.85, "{pitch}");
    assert!(json["heading_rad"].is_f64());
    if json["valid"] == true {
        assert!(json["lateral_offset_m"].is_f64());
        assert!(json["lines"]["left"]["m"].as_f64().unwrap() < 0.0);
        assert!(json["lines"]["right"]["m"].as_f64().unwrap() > 0.0);
    } else {
        assert!(json["lateral_offset_m"].is_null() && json["lines"].is_null());
    }
    assert!(json.get("flow").is_none());
    assert_eq!(json["camera"]["focal_px"], 674.92);
    // The consensus vanishing point the lines were looked for at: valid and within 10 px of the
    // database's truth (201.3, 222.2).
    let c = &json["consensus"];
    assert_eq!(c["status"], "valid", "{c}");
    let (cx, cy) = (
        c["point_px"][0].as_f64().unwrap(),
        c["point_px"][1].as_f64().unwrap(),
    );
    assert!((cx - 201.3).hypot(cy - 222.2) < 10.0, "({cx}, {cy})");
    assert!(c["sigma_px"].as_f64().unwrap() < 8.0);
    let _ = std::fs::copy(&out, std::env::temp_dir().join("agvd-york-annotated.png"));
    let png = GrayImage::load(&out).unwrap();
    assert_eq!((png.width(), png.height()), (640, 480));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn rendered_pair_reports_lines_and_flow() {
    let dir = temp_dir("inspect-pair");
    let cam = CameraParams::default();
    let r = Renderer::new(&CorridorScene::default(), &cam).unwrap();
    let p0 = RobotPose {
        x: 1.2,
        y: 4.0,
        theta: 0.05,
    };
    let p1 = RobotPose {
        y: 4.04,
        theta: 0.07,
        ..p0
    };
    let (a, b) = (dir.join("a.png"), dir.join("b.png"));
    r.render(&p0, 0).unwrap().save_png(&a).unwrap();
    r.render(&p1, 1).unwrap().save_png(&b).unwrap();
    let out = dir.join("annotated.png");
    let rep = inspect(
        &a,
        Some(&b),
        &VisionParams::default(),
        2.0,
        None,
        None,
        Some(&out),
    )
    .unwrap();
    let json = serde_json::to_value(&rep).unwrap();
    assert_eq!(json["valid"], true);
    assert!((json["heading_rad"].as_f64().unwrap() - 0.05).abs() < 0.5f64.to_radians());
    assert!((json["lateral_offset_m"].as_f64().unwrap() - 0.2).abs() < 0.02);
    // The true vanishing point: the image of the corridor direction.
    let model = CameraModel::new(&cam).unwrap();
    let l1 = model.floor_line(&p0, 0.0).unwrap();
    let l2 = model.floor_line(&p0, 2.0).unwrap();
    let vp = l1.intersect(&l2).unwrap() + model.principal_point();
    let got = &json["vanishing_point_px"];
    assert!((got[0].as_f64().unwrap() - vp.x).abs() < 1.0);
    assert!((got[1].as_f64().unwrap() - vp.y).abs() < 1.0);
    // Turning right by 0.02 rad between the frames: both windows flow left by about f·0.02 ≈ 18 px.
    let flow = &json["flow"];
    assert_eq!(flow["valid"], true, "{flow}");
    for w in flow["windows"].as_array().unwrap() {
        let f = w["flow_px_per_frame"].as_f64().unwrap();
        assert!(f < -12.0 && f > -26.0, "{w}");
    }
    let omega = flow["omega_f_rad_per_frame"].as_f64().unwrap();
    assert!((omega - 0.02).abs() < 0.003, "{omega}");
    assert!(out.is_file());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn blank_image_is_invalid_and_bad_input_is_an_error() {
    let dir = temp_dir("inspect-bad");
    let blank = dir.join("blank.png");
    GrayImage::filled(320, 240, 120).save_png(&blank).unwrap();
    let rep = inspect(
        &blank,
        None,
        &VisionParams::default(),
        2.0,
        None,
        None,
        None,
    )
    .unwrap();
    let json = serde_json::to_value(&rep).unwrap();
    assert_eq!(json["valid"], false);
    assert!(json["vanishing_point_px"].is_null() && json["heading_rad"].is_null());
    assert!(json["lines"].is_null());
    // The config's 640×480 camera scaled to the 320×240 image.
    assert!((json["camera"]["focal_px"].as_f64().unwrap() - 448.2).abs() < 1e-9);
    assert!(matches!(
        inspect(
            &dir.join("missing.png"),
            None,
            &VisionParams::default(),
            2.0,
            None,
            None,
            None
        ),
        Err(VisionError::Io { .. })
    ));
    let other = dir.join("other.png");
    GrayImage::filled(64, 48, 0).save_png(&other).unwrap();
    assert!(matches!(
        inspect(
            &blank,
            Some(&other),
            &VisionParams::default(),
            2.0,
            None,
            None,
            None
        ),
        Err(VisionError::SizeMismatch { .. })
    ));
    assert!(
        inspect(
            &blank,
            None,
            &VisionParams::default(),
            2.0,
            Some(-3.0),
            None,
            None
        )
        .is_err()
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
