//! Helpers shared by the Rust integration tests.
#![allow(dead_code)]

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::Arc;

use diffsim::Problem;

pub fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

pub fn bundled(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("diffsim_env/problems")
        .join(format!("{name}.yaml"))
}

pub fn problem(path: PathBuf) -> Arc<Problem> {
    Arc::new(Problem::from_path(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display())))
}

/// A numeric CSV with a header: column name -> values (empty cells are NaN).
pub fn read_csv(path: PathBuf) -> HashMap<String, Vec<f64>> {
    let text = std::fs::read_to_string(&path).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect();
    let mut cols: Vec<Vec<f64>> = vec![Vec::new(); header.len()];
    for line in lines.filter(|l| !l.trim().is_empty()) {
        for (i, cell) in line.split(',').enumerate() {
            cols[i].push(cell.trim().parse().unwrap_or(f64::NAN));
        }
    }
    header.into_iter().zip(cols).collect()
}
