//! A folder of scenarios: find them, run them in parallel, and sum up.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use super::expect::Verdict;

/// The result of one scenario of a folder.
#[derive(Debug, Clone, PartialEq)]
pub struct Case {
    /// The scenario's name (its file stem).
    pub name: String,
    /// Its file.
    pub file: PathBuf,
    /// Wall-clock time the run took, s (for the JUnit report only).
    pub wall_s: f64,
    /// The scenario flies on the plant's truth (`EST_TRUTH = 1`), not on its sensors.
    pub truth: bool,
    /// The verdict, or why the scenario could not be run (a bad file, an unknown parameter).
    pub result: Result<Verdict, String>,
}

impl Case {
    /// The name as reports show it: a truth scenario says so.
    pub fn label(&self) -> String {
        if self.truth {
            format!("{} (truth)", self.name)
        } else {
            self.name.clone()
        }
    }

    /// Whether the scenario ran and passed its `[expect]` table.
    pub fn passed(&self) -> bool {
        self.result.as_ref().is_ok_and(Verdict::passed)
    }
}

/// Every `*.toml` file directly in `folder`, sorted by name so reports come out in one order.
pub fn scenario_files(folder: &Path) -> std::io::Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    for entry in std::fs::read_dir(folder)? {
        let path = entry?.path();
        if path.is_file() && path.extension().is_some_and(|e| e == "toml") {
            files.push(path);
        }
    }
    files.sort();
    Ok(files)
}

/// `run` applied to every item on up to `workers` threads; results in the items' order
/// whatever order the threads finish in.
pub fn parallel_map<I: Sync, T: Send>(
    items: &[I],
    workers: usize,
    run: impl Fn(&I) -> T + Sync,
) -> Vec<T> {
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<T>>> = Mutex::new(items.iter().map(|_| None).collect());
    std::thread::scope(|scope| {
        for _ in 0..workers.clamp(1, items.len().max(1)) {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(item) = items.get(i) else { break };
                    let result = run(item);
                    results.lock().expect("a worker panicked")[i] = Some(result);
                }
            });
        }
    });
    results
        .into_inner()
        .expect("a worker panicked")
        .into_iter()
        .map(|r| r.expect("every item was run"))
        .collect()
}

/// The verdict column of the summary: what a reader needs at a glance.
fn status(case: &Case) -> &'static str {
    match &case.result {
        Err(_) => "ERROR",
        Ok(v) if !v.passed() => "FAIL",
        Ok(v) if v.expected_to_fail => "pass (fails as expected)",
        Ok(_) => "pass",
    }
}

/// The summary table of a folder's run: one line per scenario, then the totals.
pub fn summary(cases: &[Case]) -> String {
    let name_width = cases
        .iter()
        .map(|c| c.label().chars().count())
        .max()
        .unwrap_or(8)
        .max(8);
    let mut out = format!(
        "{:<name_width$}  {:<24}  {:>6}  detail\n",
        "scenario", "result", "bounds"
    );
    for case in cases {
        let (bounds, detail) = match &case.result {
            Err(e) => (String::new(), e.clone()),
            Ok(v) => {
                let held = v.checks.iter().filter(|c| c.passed()).count();
                let detail = match v.failure_reason() {
                    Some(reason) => reason,
                    None if v.expected_to_fail => {
                        let first = v.violations().next().map(ToString::to_string);
                        first.unwrap_or_default()
                    }
                    None => String::new(),
                };
                (format!("{held}/{}", v.checks.len()), detail)
            }
        };
        out.push_str(&format!(
            "{:<name_width$}  {:<24}  {bounds:>6}  {detail}\n",
            case.label(),
            status(case)
        ));
    }
    let failed = cases.iter().filter(|c| !c.passed()).count();
    out.push_str(&format!(
        "{} scenarios: {} passed, {failed} failed\n",
        cases.len(),
        cases.len() - failed
    ));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parallel_map_keeps_the_order_of_the_items() {
        let items: Vec<u64> = (0..37).collect();
        let squares = parallel_map(&items, 4, |&i| i * i);
        assert_eq!(squares, items.iter().map(|i| i * i).collect::<Vec<_>>());
        assert!(parallel_map(&[] as &[u64], 4, |&i| i).is_empty());
    }
}
