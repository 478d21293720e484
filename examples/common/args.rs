//! The examples' positional arguments: a problem file, then numbers, each with a default.

/// The command line after the program's name.
pub struct Args(std::iter::Skip<std::env::Args>);

impl Args {
    pub fn new() -> Self {
        Self(std::env::args().skip(1))
    }

    /// The next argument as a path, or `default`.
    pub fn path(&mut self, default: &str) -> String {
        self.0.next().unwrap_or_else(|| default.into())
    }

    /// The next argument as a number, or `default` (also when it is not a number).
    pub fn num<T: std::str::FromStr>(&mut self, default: T) -> T {
        self.0
            .next()
            .and_then(|s| s.parse().ok())
            .unwrap_or(default)
    }
}

/// The median of `v`.
#[allow(dead_code)] // not every example takes medians
pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}
