//! A sweep: the suite run on variants of one config, one `KEY=VALUE` override at a time (or crossed
//! with another axis), each variant in its own directory.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use crate::config::{Config, ControlMode};

use super::super::signals::RunGroup;
use super::{AxisError, ExperimentError, RunResult, run_one};

/// One variant of the config in a sweep.
#[derive(Debug, Clone)]
pub struct Point {
    /// The overrides that make it, as given (`KEY=VALUE, KEY=VALUE`); empty for the base.
    pub label: String,
    /// The config with them applied.
    pub config: Config,
}

/// Parses a `--sweep`/`--each` argument, `KEY=V1,V2,...`, into its key and values (a value cannot hold a
/// comma).
pub fn parse_axis(arg: &str) -> Result<(String, Vec<String>), AxisError> {
    let (key, values) = arg
        .split_once('=')
        .ok_or_else(|| AxisError::NoEquals(arg.to_string()))?;
    let key = key.trim();
    let values: Vec<String> = values.split(',').map(|v| v.trim().to_string()).collect();
    if key.is_empty() || values.iter().any(String::is_empty) {
        return Err(AxisError::Empty(arg.to_string()));
    }
    Ok((key.to_string(), values))
}

/// The `--set` overrides of every point of a sweep, each with its label: the base first, then each
/// value of each `sweep` axis on its own; every one of them crossed with every value of `each` (when
/// given).
pub fn sweep_overrides(
    sweep: &[(String, Vec<String>)],
    each: Option<&(String, Vec<String>)>,
) -> Vec<Vec<String>> {
    let mut rows: Vec<Vec<String>> = vec![Vec::new()];
    for (key, values) in sweep {
        rows.extend(values.iter().map(|v| vec![format!("{key}={v}")]));
    }
    match each {
        None => rows,
        Some((key, values)) => rows
            .into_iter()
            .flat_map(|r| {
                values.iter().map(move |v| {
                    let mut r = r.clone();
                    r.push(format!("{key}={v}"));
                    r
                })
            })
            .collect(),
    }
}

/// Runs every point in every mode over `seeds`, on up to `jobs` threads; returns each run with the index
/// of its point, in point, mode, seed order. Runs whose config is identical to an earlier one (a sweep
/// value equal to the base's) are not run again: their result is shared. The telemetry of point `i`
/// goes to `work/point-i/`. Every run is a member of `group`: once it is signalled, the runs under way
/// stop, none starts, and the result is an error saying how many runs had completed.
pub fn run_points(
    points: &[Point],
    modes: &[ControlMode],
    seeds: &[u64],
    work: &Path,
    jobs: usize,
    group: &RunGroup,
) -> Result<Vec<(usize, RunResult)>, ExperimentError> {
    // Every (point, mode, seed); the first of each identical config is run, the rest point at it.
    let mut tasks: Vec<(usize, ControlMode, u64)> = Vec::new();
    let mut same_as: Vec<usize> = Vec::new();
    let mut seen: HashMap<String, usize> = HashMap::new();
    for (i, p) in points.iter().enumerate() {
        let key = p.config.to_toml();
        for &mode in modes {
            for &seed in seeds {
                let id = format!("{key}\n{}\n{seed}", mode.as_str());
                let t = *seen.entry(id).or_insert(tasks.len());
                same_as.push(t);
                tasks.push((i, mode, seed));
            }
        }
    }
    let unique: Vec<usize> = (0..tasks.len()).filter(|&t| same_as[t] == t).collect();
    for i in 0..points.len() {
        let dir = point_dir(work, points.len(), i);
        std::fs::create_dir_all(&dir)
            .map_err(|source| ExperimentError::CreateDir { path: dir, source })?;
    }
    let results: Mutex<Vec<Option<Result<RunResult, ExperimentError>>>> =
        Mutex::new((0..tasks.len()).map(|_| None).collect());
    let next = AtomicUsize::new(0);
    let worker = || {
        loop {
            if group.signalled().is_some() {
                break;
            }
            let n = next.fetch_add(1, Ordering::Relaxed);
            let Some(&t) = unique.get(n) else { break };
            let (i, mode, seed) = tasks[t];
            let r = run_one(
                &points[i].config,
                mode,
                seed,
                &point_dir(work, points.len(), i),
                group,
            )
            .map_err(|e| match points[i].label.as_str() {
                "" => e,
                l => ExperimentError::Point {
                    label: l.to_string(),
                    source: Box::new(e),
                },
            });
            let failed = r.is_err();
            if let Ok(mut slots) = results.lock() {
                slots[t] = Some(r);
            }
            if failed {
                // Let the other workers finish their run, and start no new one.
                next.store(unique.len(), Ordering::Relaxed);
            }
        }
    };
    std::thread::scope(|s| {
        for _ in 1..jobs.clamp(1, unique.len().max(1)) {
            s.spawn(worker);
        }
        worker();
    });
    let mut slots = results
        .into_inner()
        .map_err(|_| ExperimentError::Panicked)?;
    if let Some(sig) = group.signalled() {
        let done = slots.iter().filter(|r| matches!(r, Some(Ok(_)))).count();
        return Err(ExperimentError::Stopped {
            signal: sig,
            done,
            total: unique.len(),
        });
    }
    let mut out = Vec::with_capacity(tasks.len());
    for (t, &(i, _, _)) in tasks.iter().enumerate() {
        let slot = &mut slots[same_as[t]];
        match slot.take() {
            Some(Ok(r)) => {
                out.push((i, r.clone()));
                *slot = Some(Ok(r));
            }
            Some(Err(e)) => return Err(e),
            None => return Err(ExperimentError::Incomplete),
        }
    }
    Ok(out)
}

fn point_dir(work: &Path, points: usize, i: usize) -> PathBuf {
    if points == 1 {
        work.to_path_buf()
    } else {
        work.join(format!("point-{i}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axes_parse_and_cross() {
        let (k, v) = parse_axis("world.plant.static_gain=0.45, 1.0,1.5").unwrap();
        assert_eq!(k, "world.plant.static_gain");
        assert_eq!(v, ["0.45", "1.0", "1.5"]);
        assert!(parse_axis("no-equals").is_err());
        assert!(parse_axis("k=1,,2").is_err());
        assert!(parse_axis("=1").is_err());
        let sweep = [
            ("a".to_string(), vec!["1".to_string(), "2".to_string()]),
            ("b".to_string(), vec!["x".to_string()]),
        ];
        let each = ("m".to_string(), vec!["p".to_string(), "q".to_string()]);
        assert_eq!(
            sweep_overrides(&sweep, None),
            vec![
                vec![],
                vec!["a=1".to_string()],
                vec!["a=2".to_string()],
                vec!["b=x".to_string()]
            ]
        );
        let crossed = sweep_overrides(&sweep, Some(&each));
        assert_eq!(crossed.len(), 8);
        assert_eq!(crossed[0], ["m=p"]);
        assert_eq!(crossed[3], ["a=1", "m=q"]);
    }
}
