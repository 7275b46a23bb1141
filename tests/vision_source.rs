//! Frame sources: order, stamps and sequence numbers, recordings, the renderer, and the faults the runtime
//! acts on (missing camera, end of a recording, frozen and black frames). The camera stage's reopening
//! with backoff is tested in tests/runtime_stages.rs and through the daemon in tests/faults_camera.rs.

use std::path::PathBuf;
use std::sync::Arc;

use agvd::clock::Time;
use agvd::sim::{CorridorScene, RenderSource, Renderer};
use agvd::vision::{
    CameraParams, FaultMonitor, FaultParams, FrameSource, GrayImage, ImageDir, RobotPose,
    V4l2Camera, VideoFile, VisionError,
};
use opencv::core::Size;
use opencv::prelude::*;
use opencv::videoio;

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
    // The daemon turns this into exit 2 or, with camera.allow_missing, a sonar-only run
    // (tests/cli_run.rs).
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
