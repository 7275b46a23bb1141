//! Per-frame vision cost on the recorded fixtures (fixtures/frames, textured stretch), at 320×240 and
//! 640×480, OpenCV on one thread. In each resolution's group:
//! - `lines`: the perspective-line stage as run (the consensus vanishing point, the lines tracked from
//!   the previous frame, acquired anew from the consensus when tracking fails or is due);
//! - `lines_acquire`: the same with tracking off, so every frame acquires its lines;
//! - `flow`: the lateral-flow stage as run (features tracked, re-detected only when lost);
//! - `vision`: the whole per-frame vision (lines + flow);
//! - `baseline_vision`: the plain OpenCV pipeline: GFTT + Lucas–Kanade in the two windows with
//!   features detected anew in every frame, Canny + HoughLinesP on the image below the configured
//!   horizon;
//! - `render`: the corridor renderer (the simulator's camera) drawing one frame.
//!
//! The frames are played forwards then backwards (a continuous drive), stamped 200 ms apart.
//!
//! `photos_640x480` runs the 51 York Urban development photographs (fixtures/york-urban) in turn:
//! `vanishing` (the consensus vanishing point alone), `flow`, `vision` and `baseline_vision` as
//! above, and `segments_640x480` (the segment detector alone at 640 px).
//!
//! Every group runs twice: `vision_<W>x<H>` measures wall-clock time (criterion's default) and
//! `vision_cpu_<W>x<H>` the benchmark thread's own CPU time (`CLOCK_THREAD_CPUTIME_ID`; OpenCV runs on
//! that thread), which is what one idle core would take even when the machine is loaded.
//!
//! `-- --paired` runs no criterion group: it times the whole vision and the baseline on the same frames
//! in turn, frame by frame (rendered 640×480 and the photos), and prints a Markdown table of their CPU
//! times and ratio ([`paired`]).

use std::path::Path;
use std::sync::Arc;

use agvd::clock::Time;
use agvd::sim::fixtures::read_truth;
use agvd::sim::{CorridorScene, Renderer};
use agvd::vision::segments::{SegmentDetector, SegmentParams};
use agvd::vision::vanishing::{VanishingParams, VanishingPointFinder};
use agvd::vision::{
    CameraModel, CameraParams, FlowParams, FlowTracker, Frame, GrayImage, LineDetector, LineParams,
    RobotPose,
};
use std::time::Duration;

use criterion::measurement::{Measurement, ValueFormatter, WallTime};
use criterion::{Criterion, criterion_group};

/// CPU time of the calling thread.
struct ThreadCpu;

fn thread_cpu_now() -> Duration {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_THREAD_CPUTIME_ID is supported on Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return Duration::ZERO;
    }
    Duration::new(
        ts.tv_sec.max(0) as u64,
        ts.tv_nsec.clamp(0, 999_999_999) as u32,
    )
}

static WALL: WallTime = WallTime;

impl Measurement for ThreadCpu {
    type Intermediate = Duration;
    type Value = Duration;

    fn start(&self) -> Duration {
        thread_cpu_now()
    }

    fn end(&self, i: Duration) -> Duration {
        thread_cpu_now().saturating_sub(i)
    }

    fn add(&self, a: &Duration, b: &Duration) -> Duration {
        *a + *b
    }

    fn zero(&self) -> Duration {
        Duration::ZERO
    }

    fn to_f64(&self, v: &Duration) -> f64 {
        v.as_nanos() as f64
    }

    fn formatter(&self) -> &dyn ValueFormatter {
        WALL.formatter()
    }
}

fn load(res: &str) -> Vec<Arc<GrayImage>> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures/frames")
        .join(res)
        .join("textured");
    let rows = read_truth(&dir).expect("fixtures/frames: run the fixture recorder");
    let mut imgs: Vec<Arc<GrayImage>> = rows
        .iter()
        .map(|r| Arc::new(GrayImage::load(&dir.join(&r.file)).expect("fixture image")))
        .collect();
    // Forwards then backwards: 0, 1, …, n−1, n−2, …, 1.
    let back: Vec<_> = imgs
        .iter()
        .rev()
        .skip(1)
        .take(imgs.len() - 2)
        .cloned()
        .collect();
    imgs.extend(back);
    imgs
}

/// Frames cycling through `imgs` with increasing stamps.
struct Feed {
    imgs: Vec<Arc<GrayImage>>,
    k: u64,
}

impl Feed {
    fn next(&mut self) -> Frame {
        let i = (self.k % self.imgs.len() as u64) as usize;
        let f = Frame {
            seq: self.k,
            stamp: Time::from_millis(200 * self.k),
            image: self.imgs[i].clone(),
        };
        self.k += 1;
        f
    }
}

/// The plain OpenCV pipeline the issue compares against: GFTT + LK in the two windows (features
/// detected anew every frame) and Canny + HoughLinesP on the image below the configured horizon.
struct Baseline {
    tracker: FlowTracker,
    top: i32,
    edges: opencv::core::Mat,
    segs: opencv::core::Vector<opencv::core::Vec4i>,
}

impl Baseline {
    fn new(model: &CameraModel) -> Baseline {
        let fp = FlowParams {
            redetect_every_frame: true,
            ..FlowParams::default()
        };
        let (_, h) = model.image_size();
        Baseline {
            tracker: FlowTracker::new(&fp, model).expect("flow"),
            top: (model.principal_point().y + model.horizon_ry_px()).clamp(0.0, h as f64 - 10.0)
                as i32,
            edges: opencv::core::Mat::default(),
            segs: opencv::core::Vector::new(),
        }
    }

    fn process(&mut self, f: &Frame) -> (usize, bool) {
        let (w, h) = (f.image.width() as i32, f.image.height() as i32);
        let mat = f.image.as_mat().expect("mat");
        let roi =
            opencv::core::Mat::roi(&mat, opencv::core::Rect::new(0, self.top, w, h - self.top))
                .expect("roi");
        opencv::imgproc::canny(&roi, &mut self.edges, 60.0, 150.0, 3, false).expect("canny");
        opencv::imgproc::hough_lines_p(
            &self.edges,
            &mut self.segs,
            1.0,
            1f64.to_radians(),
            30,
            0.05 * f64::from(w),
            0.01 * f64::from(w),
        )
        .expect("hough");
        (self.segs.len(), self.tracker.process(f).valid())
    }
}

fn bench_resolution<M: Measurement>(c: &mut Criterion<M>, prefix: &str, cam: CameraParams) {
    let res = format!("{}x{}", cam.image_width_px, cam.image_height_px);
    let model = CameraModel::new(&cam).expect("camera");
    let imgs = load(&res);
    let mut g = c.benchmark_group(format!("{prefix}_{res}"));
    let lines_acq = LineParams {
        track: false,
        ..LineParams::default()
    };
    let vp = VanishingParams::default();
    let feed = || Feed {
        imgs: imgs.clone(),
        k: 0,
    };
    for (name, lp) in [
        ("lines", LineParams::default()),
        ("lines_acquire", lines_acq),
    ] {
        let mut det = LineDetector::new(&lp, &vp, &model, 2.0).expect("lines");
        let mut f = feed();
        g.bench_function(name, |b| b.iter(|| det.process(&f.next())));
    }
    {
        let mut tr = FlowTracker::new(&FlowParams::default(), &model).expect("flow");
        let mut f = feed();
        g.bench_function("flow", |b| b.iter(|| tr.process(&f.next())));
    }
    {
        let mut det = LineDetector::new(&LineParams::default(), &vp, &model, 2.0).expect("lines");
        let mut tr = FlowTracker::new(&FlowParams::default(), &model).expect("flow");
        let mut f = feed();
        g.bench_function("vision", |b| {
            b.iter(|| {
                let fr = f.next();
                (det.process(&fr), tr.process(&fr))
            })
        });
    }
    {
        let mut base = Baseline::new(&model);
        let mut f = feed();
        g.bench_function("baseline_vision", |b| b.iter(|| base.process(&f.next())));
    }
    // The synthetic camera itself (the simulator renders 5 frames per simulated second).
    let renderer = Renderer::new(&CorridorScene::paper_experiment(40.0), &cam).expect("renderer");
    let mut k = 0u64;
    g.bench_function("render", |b| {
        b.iter(|| {
            k += 1;
            let pose = RobotPose {
                x: 1.0,
                y: 2.0 + 0.04 * (k % 400) as f64,
                theta: 0.02,
            };
            renderer.render(&pose, k)
        })
    });
    g.finish();
}

/// The development photographs (fixtures/york-urban, 640×480 JPEG) with the camera they were taken
/// with (focal 674.92 px, principal point 307.55, 251.45).
fn photos() -> (Vec<GrayImage>, CameraModel) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/york-urban");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .expect("fixtures/york-urban")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "jpg"))
        .collect();
    files.sort();
    let imgs = files
        .iter()
        .map(|f| GrayImage::load(f).expect("photo"))
        .collect();
    let f = 674.92;
    let base = CameraParams::default();
    let cam = CameraParams {
        alpha_x_px_per_m: f / base.lambda_m,
        alpha_y_px_per_m: f / base.lambda_m,
        principal_x_px: 307.55,
        principal_y_px: 251.45,
        ..base
    };
    (imgs, CameraModel::new(&cam).expect("camera"))
}

/// `imgs` as consecutive frames, 200 ms apart.
fn stamped(imgs: &[GrayImage]) -> Vec<Frame> {
    imgs.iter()
        .enumerate()
        .map(|(i, im)| Frame {
            seq: i as u64,
            stamp: Time::from_millis(200 * i as u64),
            image: Arc::new(im.clone()),
        })
        .collect()
}

/// Real frames: the consensus vanishing point on each development photo in turn.
fn bench_photos<M: Measurement>(c: &mut Criterion<M>, prefix: &str) {
    let (imgs, model) = photos();
    let mut g = c.benchmark_group(format!("{prefix}_photos_640x480"));
    let mut finder =
        VanishingPointFinder::new(&VanishingParams::default(), &model).expect("finder");
    let mut k = 0usize;
    g.bench_function("vanishing", |b| {
        b.iter(|| {
            k += 1;
            finder.reset();
            finder.find(&imgs[k % imgs.len()]).status
        })
    });
    // The whole per-frame vision as it runs (the line stage with its consensus, the flow stage),
    // against the plain OpenCV pipeline.
    let frames = stamped(&imgs);
    {
        // The flow stage alone: consecutive photos are unrelated, so every track fails the
        // forward–backward check and every frame re-detects (the stage's worst case).
        let mut tr = FlowTracker::new(&FlowParams::default(), &model).expect("flow");
        let mut k = 0usize;
        g.bench_function("flow", |b| {
            b.iter(|| {
                k += 1;
                tr.process(&frames[k % frames.len()])
            })
        });
    }
    {
        let mut det = LineDetector::new(
            &LineParams::default(),
            &VanishingParams::default(),
            &model,
            2.0,
        )
        .expect("lines");
        let mut tr = FlowTracker::new(&FlowParams::default(), &model).expect("flow");
        let mut k = 0usize;
        g.bench_function("vision", |b| {
            b.iter(|| {
                k += 1;
                let f = &frames[k % frames.len()];
                (det.process(f), tr.process(f))
            })
        });
    }
    {
        let mut base = Baseline::new(&model);
        let mut k = 0usize;
        g.bench_function("baseline_vision", |b| {
            b.iter(|| {
                k += 1;
                base.process(&frames[k % frames.len()])
            })
        });
    }
    // The segment detector alone, on the photos at the finder's working size (640×480).
    let smalls: Vec<opencv::core::Mat> = imgs
        .iter()
        .map(|i| {
            let mut m = opencv::core::Mat::default();
            opencv::imgproc::resize(
                &i.as_mat().expect("mat"),
                &mut m,
                opencv::core::Size::new(640, 480),
                0.0,
                0.0,
                opencv::imgproc::INTER_AREA,
            )
            .expect("resize");
            m
        })
        .collect();
    let mut det = SegmentDetector::new(SegmentParams::default());
    let mut out = Vec::new();
    g.bench_function("segments_640x480", |b| {
        b.iter(|| {
            k += 1;
            det.detect(&smalls[k % smalls.len()], &mut out)
                .expect("segments");
            out.len()
        })
    });
    g.finish();
}

fn vision(c: &mut Criterion) {
    opencv::core::set_num_threads(1).expect("OpenCV threads");
    bench_resolution(c, "vision", CameraParams::default().scaled(0.5));
    bench_resolution(c, "vision", CameraParams::default());
    bench_photos(c, "vision");
}

fn vision_cpu(c: &mut Criterion<ThreadCpu>) {
    opencv::core::set_num_threads(1).expect("OpenCV threads");
    bench_resolution(c, "vision_cpu", CameraParams::default().scaled(0.5));
    bench_resolution(c, "vision_cpu", CameraParams::default());
    bench_photos(c, "vision_cpu");
}

/// The whole vision and the baseline on the same frames in turn, frame by frame, each timed by the
/// thread's CPU clock: both see the same moments of a shared machine, so their ratio holds even when
/// the machine's speed drifts between criterion's groups. Seven rounds of `frames` frames after one
/// of warm-up; prints each side's median milliseconds per frame and the ratio's median and range.
fn paired(name: &str, frames: &[Frame], model: &CameraModel, per_round: usize) {
    let mut det = LineDetector::new(
        &LineParams::default(),
        &VanishingParams::default(),
        model,
        2.0,
    )
    .expect("lines");
    let mut tr = FlowTracker::new(&FlowParams::default(), model).expect("flow");
    let mut base = Baseline::new(model);
    let mut k = 0usize;
    let mut rounds: Vec<(f64, f64)> = Vec::new();
    for round in 0..8 {
        let (mut ours, mut theirs) = (Duration::ZERO, Duration::ZERO);
        for _ in 0..per_round {
            // Each side sees its own stream of increasing stamps (the trackers need them).
            let src = &frames[k % frames.len()];
            let f = Frame {
                seq: k as u64,
                stamp: Time::from_millis(200 * k as u64),
                image: src.image.clone(),
            };
            k += 1;
            let t0 = thread_cpu_now();
            std::hint::black_box((det.process(&f), tr.process(&f)));
            let t1 = thread_cpu_now();
            std::hint::black_box(base.process(&f));
            let t2 = thread_cpu_now();
            ours += t1.saturating_sub(t0);
            theirs += t2.saturating_sub(t1);
        }
        if round > 0 {
            let n = per_round as f64;
            rounds.push((ours.as_secs_f64() * 1e3 / n, theirs.as_secs_f64() * 1e3 / n));
        }
    }
    let med = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let ratios: Vec<f64> = rounds.iter().map(|(a, b)| a / b).collect();
    let (lo, hi) = ratios
        .iter()
        .fold((f64::MAX, f64::MIN), |(l, h), &r| (l.min(r), h.max(r)));
    println!(
        "| {name} | {:.2} | {:.2} | {:.3} | {lo:.3}–{hi:.3} |",
        med(rounds.iter().map(|r| r.0).collect()),
        med(rounds.iter().map(|r| r.1).collect()),
        med(ratios),
    );
}

/// `--paired`: the paired table of [`paired`] on the rendered drive at 640×480 and on the photos.
fn paired_table() {
    opencv::core::set_num_threads(1).expect("OpenCV threads");
    println!("| frames | vision ms | baseline ms | ratio (median) | ratio (range of 7) |");
    println!("|---|---|---|---|---|");
    let cam = CameraParams::default();
    let model = CameraModel::new(&cam).expect("camera");
    let drive: Vec<Frame> = {
        let mut f = Feed {
            imgs: load(&format!("{}x{}", cam.image_width_px, cam.image_height_px)),
            k: 0,
        };
        (0..f.imgs.len()).map(|_| f.next()).collect()
    };
    paired("rendered drive 640×480", &drive, &model, 400);
    let (imgs, model) = photos();
    paired("York photos 640×480", &stamped(&imgs), &model, 204);
}

criterion_group!(benches, vision);
criterion_group! {
    name = benches_cpu;
    config = Criterion::default().with_measurement(ThreadCpu);
    targets = vision_cpu
}

fn main() {
    if std::env::args().any(|a| a == "--paired") {
        paired_table();
        return;
    }
    benches();
    benches_cpu();
    Criterion::default().configure_from_args().final_summary();
}
