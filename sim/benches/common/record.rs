//! Figure records: every bench binary prints a markdown table and writes its figures as
//! JSON into `target/bench/` (the schema `bench/report.py` reads).

use serde_json::{json, Value};
use std::path::PathBuf;

/// Median, min and max of repeated measurements.
pub fn stats(mut v: Vec<f64>) -> (f64, f64, f64) {
    v.sort_by(f64::total_cmp);
    (v[v.len() / 2], v[0], v[v.len() - 1])
}

/// Figures of one bench binary.
#[derive(Default)]
pub struct Record {
    figures: Vec<Value>,
    series: Vec<Value>,
}

impl Record {
    pub fn new() -> Self {
        println!("| figure | target | median | min – max | unit |");
        println!("|---|---|---|---|---|");
        Record::default()
    }

    /// One figure; `pass` is judged by the caller against `target` (None: no target).
    pub fn figure(
        &mut self,
        name: &str,
        target: Option<&str>,
        (median, min, max): (f64, f64, f64),
        unit: &str,
        pass: Option<bool>,
    ) {
        println!(
            "| {name} | {} | {median:.4e} | {min:.4e} – {max:.4e} | {unit} |",
            target.unwrap_or("")
        );
        self.figures.push(json!({
            "name": name, "target": target, "median": median, "min": min, "max": max,
            "unit": unit, "pass": pass,
        }));
    }

    /// A figure whose target, if `goal` gives one (its text and its threshold), is to be
    /// at least the threshold.
    #[allow(dead_code)]
    pub fn at_least(
        &mut self,
        name: &str,
        goal: Option<(&str, f64)>,
        r: (f64, f64, f64),
        unit: &str,
    ) {
        let (target, pass) = goal.map_or((None, None), |(t, v)| (Some(t), Some(r.0 >= v)));
        self.figure(name, target, r, unit, pass);
    }

    /// A figure measured once.
    pub fn single(
        &mut self,
        name: &str,
        target: Option<&str>,
        v: f64,
        unit: &str,
        pass: Option<bool>,
    ) {
        println!("| {name} | {} | {v:.4e} | | {unit} |", target.unwrap_or(""));
        self.figures.push(json!({
            "name": name, "target": target, "median": v, "min": null, "max": null,
            "unit": unit, "pass": pass,
        }));
    }

    /// A point of the stepping plot's held-command curve.
    #[allow(dead_code)]
    pub fn point(&mut self, robots: usize, threads: usize, r: (f64, f64, f64)) {
        self.point_of("held", robots, threads, r);
    }

    /// A point of one curve (`kind`: "held", "commanded") of the stepping plot.
    #[allow(dead_code)]
    pub fn point_of(
        &mut self,
        kind: &str,
        robots: usize,
        threads: usize,
        (median, min, max): (f64, f64, f64),
    ) {
        self.series.push(json!({
            "kind": kind, "robots": robots, "threads": threads, "median": median,
            "min": min, "max": max,
        }));
    }

    /// Write `target/bench/<name>.json` (or `$FLEETSIM_BENCH_DIR/<name>.json`).
    pub fn write(&self, name: &str) {
        let dir = std::env::var_os("FLEETSIM_BENCH_DIR").map_or_else(
            || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/bench"),
            PathBuf::from,
        );
        let path = dir.join(format!("{name}.json"));
        let body = json!({"figures": self.figures, "series": self.series});
        let written =
            std::fs::create_dir_all(&dir).and_then(|()| std::fs::write(&path, body.to_string()));
        match written {
            Ok(()) => eprintln!("wrote {}", path.display()),
            Err(e) => eprintln!("could not write {}: {e}", path.display()),
        }
    }
}
