//! Frame sources: order, stamps and sequence numbers, recordings, the renderer, and the faults the runtime
//! acts on (missing camera, end of a recording, frozen and black frames).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use agvd::clock::Time;
use agvd::sim::{CorridorScene, RenderSource, Renderer};
use agvd::vision::{
    CameraParams, FaultMonitor, FaultParams, Frame, FrameSource, Grab, GrayImage, ImageDir,
    RobotPose, SupervisedSource, V4l2Camera, VideoFile, VisionError,
};
use opencv::core::Size;
use opencv::prelude::*;
use opencv::videoio;
use std::collections::VecDeque;

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("agvd-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn small_renderer() -> Renderer {
    Renderer::new(
        &CorridorScene::default(),
        &CameraParams::default().scaled(0.25),
    )
    .unwrap()
}

fn pose(k: u64) -> RobotPose {
    RobotPose {
        x: 1.0,
        y: 2.0 + 0.05 * k as f64,
        theta: 0.0,
    }
}

#[test]
fn image_directory_in_name_order_with_stamps_and_end() {
    let d = temp_dir("imgdir");
    let r = small_renderer();
    let imgs: Vec<GrayImage> = (0..4).map(|k| r.render(&pose(k), k).unwrap()).collect();
    // Written out of order; names sort as 000, 001, 002, 010.
    for (name, k) in [
        ("f010.png", 3),
        ("f001.png", 1),
        ("f000.png", 0),
        ("f002.png", 2),
    ] {
        imgs[k].save_png(&d.join(name)).unwrap();
    }
    std::fs::write(d.join("notes.txt"), "not an image").unwrap();
    let mut src = ImageDir::open(&d, 160, 120).unwrap();
    assert_eq!(src.files().len(), 4);
    for (k, img) in imgs.iter().enumerate() {
        let f = src.grab(Time::from_millis(100 * k as u64)).unwrap();
        assert_eq!(
            (f.seq, f.stamp),
            (k as u64, Time::from_millis(100 * k as u64))
        );
        assert_eq!(&*f.image, img);
    }
    assert!(matches!(
        src.grab(Time::from_millis(500)),
        Err(VisionError::EndOfStream)
    ));
    // Reopening rewinds; sequence numbers keep counting.
    src.reopen().unwrap();
    assert_eq!(src.grab(Time::from_millis(600)).unwrap().seq, 4);
    // Wrong size, missing directory, empty directory: errors, not panics.
    let mut wrong = ImageDir::open(&d, 320, 240).unwrap();
    assert!(matches!(
        wrong.grab(Time::ZERO),
        Err(VisionError::SizeMismatch { got_w: 160, .. })
    ));
    assert!(matches!(
        ImageDir::open(&d.join("nope"), 160, 120),
        Err(VisionError::Io { .. })
    ));
    let empty = temp_dir("imgdir-empty");
    assert!(ImageDir::open(&empty, 160, 120).is_err());
    std::fs::remove_dir_all(&d).unwrap();
    std::fs::remove_dir_all(&empty).unwrap();
}

#[test]
fn video_file_round_trip() {
    let d = temp_dir("video");
    let path = d.join("drive.avi");
    let r = small_renderer();
    let imgs: Vec<GrayImage> = (0..6).map(|k| r.render(&pose(k), k).unwrap()).collect();
    {
        let fourcc = videoio::VideoWriter::fourcc('M', 'J', 'P', 'G').unwrap();
        let mut w = videoio::VideoWriter::new_with_backend(
            path.to_str().unwrap(),
            videoio::CAP_OPENCV_MJPEG,
            fourcc,
            5.0,
            Size::new(160, 120),
            true,
        )
        .unwrap();
        assert!(w.is_opened().unwrap());
        for img in &imgs {
            let mut bgr = opencv::core::Mat::default();
            opencv::imgproc::cvt_color(
                &img.as_mat().unwrap(),
                &mut bgr,
                opencv::imgproc::COLOR_GRAY2BGR,
                0,
            )
            .unwrap();
            w.write(&bgr).unwrap();
        }
        w.release().unwrap();
    }
    let mut src = VideoFile::open(&path, 160, 120).unwrap();
    for (k, img) in imgs.iter().enumerate() {
        let f = src.grab(Time::from_millis(200 * k as u64)).unwrap();
        assert_eq!(f.seq, k as u64);
        // JPEG is lossy: the frames agree on average to a few grey levels.
        let mad = f
            .image
            .data()
            .iter()
            .zip(img.data())
            .map(|(&a, &b)| (f64::from(a) - f64::from(b)).abs())
            .sum::<f64>()
            / img.data().len() as f64;
        assert!(mad < 4.0, "frame {k}: mean abs difference {mad}");
    }
    assert!(matches!(
        src.grab(Time::ZERO),
        Err(VisionError::EndOfStream)
    ));
    src.reopen().unwrap();
    assert!(src.grab(Time::ZERO).is_ok());
    assert!(VideoFile::open(&d.join("missing.avi"), 160, 120).is_err());
    std::fs::write(d.join("junk.avi"), b"not a video at all").unwrap();
    assert!(VideoFile::open(&d.join("junk.avi"), 160, 120).is_err());
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn missing_camera_is_a_clear_error() {
    let e = V4l2Camera::open(
        std::path::Path::new("/dev/agvd-no-such-camera"),
        640,
        480,
        5.0,
        &FaultParams::default(),
    )
    .err()
    .unwrap();
    assert!(matches!(e, VisionError::CameraMissing { .. }), "{e:?}");
    let msg = e.to_string();
    assert!(msg.contains("/dev/agvd-no-such-camera") && msg.contains("could not be opened"));
    // Through the config: the same error; "none" and "sim" open nothing here.
    let mut cfg = agvd::config::CameraConfig {
        source: agvd::config::CameraSourceKind::V4l2,
        device: PathBuf::from("/dev/agvd-no-such-camera"),
        ..agvd::config::CameraConfig::default()
    };
    let params = agvd::vision::VisionParams::default();
    assert!(matches!(
        agvd::vision::open_source(&cfg, &params),
        Err(VisionError::CameraMissing { .. })
    ));
    cfg.source = agvd::config::CameraSourceKind::None;
    assert!(agvd::vision::open_source(&cfg, &params).unwrap().is_none());
    cfg.source = agvd::config::CameraSourceKind::Images;
    cfg.path = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/frames/640x480/door");
    let mut src = agvd::vision::open_source(&cfg, &params).unwrap().unwrap();
    assert_eq!(src.grab(Time::ZERO).unwrap().image.width(), 640);
}

#[test]
fn renderer_source_renders_the_pose_of_each_grab() {
    let r = small_renderer();
    let expect: Vec<GrayImage> = (0..3).map(|k| r.render(&pose(k), k).unwrap()).collect();
    // The pose function turns the grab time into a pose (200 ms per 5 cm).
    let mut src = RenderSource::new(r, Box::new(|t: Time| pose(t.as_nanos() / 200_000_000)));
    for (k, img) in expect.iter().enumerate() {
        let f = src.grab(Time::from_millis(200 * k as u64)).unwrap();
        assert_eq!(f.seq, k as u64);
        assert_eq!(&*f.image, img);
    }
    // A pose outside the corridor is an error.
    let mut bad = RenderSource::new(
        small_renderer(),
        Box::new(|_| RobotPose {
            x: -1.0,
            y: 0.0,
            theta: 0.0,
        }),
    );
    assert!(bad.grab(Time::ZERO).is_err());
    assert!(src.describe().contains("160x120"));
}

#[test]
fn frozen_and_black_streams_are_detected() {
    let r = small_renderer();
    let mut m = FaultMonitor::new(&FaultParams::default());
    let still = Arc::new(r.render(&pose(0), 0).unwrap());
    // Rendered frames with fresh noise are never frozen.
    for k in 0..10 {
        m.check(&r.render(&pose(0), k).unwrap()).unwrap();
    }
    let results: Vec<bool> = (0..6).map(|_| m.check(&still).is_ok()).collect();
    assert_eq!(results, [true, true, true, true, false, false]);
    m.reset();
    assert!(m.check(&still).is_ok());
    // A black frame (lens covered, sensor noise only).
    let mut black = GrayImage::filled(160, 120, 2);
    black.data_mut()[77] = 9;
    assert!(matches!(m.check(&black), Err(VisionError::Black { .. })));
}

/// A scripted camera: each grab pops the next result, each reopen the next success flag.
struct Script {
    grabs: VecDeque<Result<GrayImage, VisionError>>,
    reopens: VecDeque<bool>,
    seq: u64,
}

impl FrameSource for Script {
    fn grab(&mut self, now: Time) -> Result<Frame, VisionError> {
        let img = self
            .grabs
            .pop_front()
            .unwrap_or(Err(VisionError::EndOfStream))?;
        self.seq += 1;
        Ok(Frame {
            seq: self.seq - 1,
            stamp: now,
            image: Arc::new(img),
        })
    }

    fn reopen(&mut self) -> Result<(), VisionError> {
        if self.reopens.pop_front().unwrap_or(false) {
            Ok(())
        } else {
            Err(VisionError::CameraMissing {
                device: "/dev/video9".into(),
            })
        }
    }

    fn describe(&self) -> String {
        "scripted camera".into()
    }
}

#[test]
fn supervised_source_marks_faults_and_reopens_with_backoff() {
    let img = |v: u8| {
        let mut g = GrayImage::filled(8, 8, 100);
        g.data_mut()[0] = v;
        Ok(g)
    };
    let gone = || {
        Err(VisionError::CameraDisappeared {
            device: "/dev/video9".into(),
        })
    };
    let mut grabs: VecDeque<_> = VecDeque::new();
    grabs.push_back(img(1));
    for _ in 0..5 {
        grabs.push_back(img(2)); // the same frame five times: frozen on the fifth
    }
    grabs.push_back(img(3));
    grabs.push_back(gone());
    grabs.push_back(Ok(GrayImage::filled(8, 8, 1))); // black
    grabs.push_back(img(4));
    let script = Script {
        grabs,
        reopens: [true, false, true, true].into_iter().collect(),
        seq: 0,
    };
    let mut s = SupervisedSource::new(Box::new(script), &FaultParams::default());
    let mut log = Vec::new();
    for ms in [
        0, 200, 400, 600, 800, 1000, 1200, 1600, 1800, 2000, 2400, 3000, 3400, 3600, 5400, 5600,
        5800,
    ] {
        let what = match s.grab(Time::from_millis(ms)) {
            Grab::Frame(f) => {
                assert_eq!(f.stamp, Time::from_millis(ms));
                format!("frame{}", f.seq)
            }
            Grab::Fault(VisionError::Frozen { count }) => format!("frozen{count}"),
            Grab::Fault(VisionError::Black { .. }) => "black".into(),
            Grab::Fault(VisionError::CameraDisappeared { .. }) => "gone".into(),
            Grab::Fault(VisionError::CameraMissing { .. }) => "missing".into(),
            Grab::Fault(VisionError::EndOfStream) => "end".into(),
            Grab::Fault(e) => format!("{e}"),
            Grab::Waiting => "wait".into(),
        };
        log.push(format!("{ms}:{what}"));
    }
    // Backoff: 0.5 s after the first fault; after a good frame it restarts at 0.5 s, then doubles while
    // the faults go on (1 s, 2 s), and resets on the next good frame.
    assert_eq!(
        log,
        [
            "0:frame0",
            "200:frame1",
            "400:frame2",
            "600:frame3",
            "800:frame4",
            "1000:frozen5",
            "1200:wait",
            "1600:frame6",
            "1800:gone",
            "2000:wait",
            "2400:missing",
            "3000:wait",
            "3400:black",
            "3600:wait",
            "5400:frame8",
            "5600:end",
            "5800:end",
        ]
    );
    assert_eq!((s.faults(), s.reopens()), (4, 3));
    assert_eq!(s.next_attempt(), None);
}
