//! The whole default simulated mission, headless, timed: `cargo bench --bench mission`.
//!
//! Runs `config/sim.toml` (the embedded default, 150 s) and `config/paper-experiment.toml` (140 s)
//! under the virtual clock through [`agvd::daemon::run`], as `agvd --config …` does, without the SVG
//! figures (written after the run, not part of it), and prints one row per run: simulated seconds,
//! wall-clock seconds, the real-time factor (simulated ÷ wall), and the run's true lateral RMS and
//! vision validity. `config/sim.toml` is run plain (as shipped), `+clutter` (the six clutter kinds
//! on) and `+everything` (clutter, exposure drift, vibration and lens distortion, undistorted by the
//! pipeline); `config/paper-experiment.toml` as shipped, which has all of it on.
//!
//! Extra arguments pick rows by name (`cargo bench --bench mission -- sim sim+clutter`); `--quick`
//! runs each mission for 30 simulated seconds only; `--repeat N` runs each row N times and reports
//! the fastest (the machine may be shared: the fastest run is the one least disturbed). This is a plain binary (`harness = false`): a mission
//! takes seconds, and one run is the measurement (the virtual clock makes it deterministic; only
//! the wall time varies).

use std::path::{Path, PathBuf};
use std::time::Instant;

use agvd::config::Config;
use agvd::daemon::{Inputs, run};

/// The six clutter kinds on (`--set` overrides, as `agvd --config … --set …` takes them).
pub const CLUTTER: &[&str] = &[
    "world.corridor.clutter.door_frames.enabled=true",
    "world.corridor.clutter.posters.enabled=true",
    "world.corridor.clutter.skirting.enabled=true",
    "world.corridor.clutter.ceiling_lights.enabled=true",
    "world.corridor.clutter.tiles.enabled=true",
    "world.corridor.clutter.reflections.enabled=true",
];

/// With [`CLUTTER`]: every other renderer feature on.
pub const REST: &[&str] = &[
    "world.corridor.exposure.drift_stops=0.3",
    "world.vibration.pitch_rms_deg=0.2",
    "world.vibration.roll_rms_deg=0.2",
    "world.vibration.bump_pitch_rms_deg=0.3",
    "vision.camera.k1=-0.25",
    "vision.camera.k2=0.08",
];

fn load(config: &Path, sets: &[String]) -> Config {
    match agvd::config::load(Some(config), sets) {
        Ok(c) => c,
        Err(errors) => {
            for e in errors {
                eprintln!("{e}");
            }
            std::process::exit(2);
        }
    }
}

fn main() {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| a != "--bench")
        .collect();
    let quick = args.iter().any(|a| a == "--quick");
    let repeat: usize = args
        .iter()
        .position(|a| a == "--repeat")
        .and_then(|i| args.get(i + 1))
        .and_then(|n| n.parse().ok())
        .unwrap_or(1)
        .max(1);
    let filters: Vec<&String> = args
        .iter()
        .filter(|a| !a.starts_with("--") && a.parse::<usize>().is_err())
        .collect();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let tmp = std::env::temp_dir().join(format!("agvd-bench-mission-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).expect("temporary directory");
    // The paper experiment as shipped already has every realism on.
    let runs: [(&str, &str, &[&[&str]]); 4] = [
        ("sim", "config/sim.toml", &[]),
        ("sim+clutter", "config/sim.toml", &[CLUTTER]),
        ("sim+everything", "config/sim.toml", &[CLUTTER, REST]),
        ("paper-experiment", "config/paper-experiment.toml", &[]),
    ];
    println!(
        "{:<30} {:>10} {:>9} {:>10} {:>8} {:>9}",
        "mission", "simulated", "wall", "real-time", "lateral", "vision"
    );
    println!(
        "{:<30} {:>10} {:>9} {:>10} {:>8} {:>9}",
        "", "s", "s", "factor", "RMS m", "valid %"
    );
    for (name, config, features) in runs {
        if !filters.is_empty() && !filters.iter().any(|f| f.as_str() == name) {
            continue;
        }
        let mut sets: Vec<String> = features
            .iter()
            .flat_map(|f| f.iter().map(|s| s.to_string()))
            .collect();
        if quick {
            sets.push("run.duration_s=30".to_string());
        }
        let csv: PathBuf = tmp.join(format!("{name}.csv"));
        sets.push(format!("telemetry.csv={}", csv.display()));
        sets.push("telemetry.figures=".to_string());
        let cfg = load(&root.join(config), &sets);
        let mut wall = f64::INFINITY;
        let mut summary = None;
        for _ in 0..repeat {
            let t0 = Instant::now();
            let s = run(&cfg, Inputs::Live).expect("the mission runs");
            wall = wall.min(t0.elapsed().as_secs_f64());
            summary = Some(s);
        }
        let Some(summary) = summary else { continue };
        let t = &summary.totals;
        let simulated = t.rows as f64 * t.tick_s;
        println!(
            "{:<30} {:>10.1} {:>9.2} {:>9.1}x {:>8.3} {:>9.0}",
            name,
            simulated,
            wall,
            simulated / wall,
            t.rms_lateral_m().unwrap_or(f64::NAN),
            100.0 * t.vision_rows as f64 / (t.rows as f64).max(1.0),
        );
    }
    let _ = std::fs::remove_dir_all(&tmp);
}
