//! Which slice of a sweep this process runs: `--shard K/N` (K from 0), or the index a batch
//! system puts in the environment, so one command line serves every engine:
//!
//! | source | index | count |
//! |---|---|---|
//! | `--shard K/N` | K | N |
//! | `SWEEP_SHARD=K/N` (a GitHub Actions matrix sets it in `env:`) | K | N |
//! | Kubernetes Indexed Job | `JOB_COMPLETION_INDEX` | `SWEEP_SHARDS` |
//! | Slurm job array | `SLURM_ARRAY_TASK_ID` − `SLURM_ARRAY_TASK_MIN` (0 if unset) | `SLURM_ARRAY_TASK_COUNT` |
//!
//! The first source present wins, in that order. Shard K of N runs the cases
//! `[K·C/N, (K+1)·C/N)` of C: contiguous, the same on any machine.

use std::ops::Range;

/// One slice of a sweep: shard `index` of `count`, `index` from 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// This shard, from 0.
    pub index: u64,
    /// Shards in all.
    pub count: u64,
}

impl Shard {
    /// The whole sweep.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// Checks `index` of `count`; `what` names where they came from.
    pub fn new(index: u64, count: u64, what: &str) -> Result<Shard, String> {
        if count == 0 {
            return Err(format!(
                "{what}: {index}/{count}: the shard count must be at least 1"
            ));
        }
        if index >= count {
            return Err(format!(
                "{what}: shard {index}/{count} is out of range: shards are 0 to {} of {count}",
                count - 1
            ));
        }
        Ok(Shard { index, count })
    }

    /// Reads `K/N`.
    pub fn parse(text: &str, what: &str) -> Result<Shard, String> {
        let (k, n) = text
            .split_once('/')
            .ok_or_else(|| format!("{what}: `{text}` is not K/N (shard K of N, K from 0)"))?;
        let number = |s: &str| {
            s.trim()
                .parse::<u64>()
                .map_err(|_| format!("{what}: `{text}`: `{s}` is not a whole number"))
        };
        Shard::new(number(k)?, number(n)?, what)
    }

    /// The shard from `--shard` or, without it, from the environment (`env` looks a variable
    /// up); the whole sweep when neither says.
    pub fn select(
        flag: Option<&str>,
        env: impl Fn(&str) -> Option<String>,
    ) -> Result<Shard, String> {
        if let Some(text) = flag {
            return Shard::parse(text, "--shard");
        }
        if let Some(text) = env("SWEEP_SHARD") {
            return Shard::parse(&text, "SWEEP_SHARD");
        }
        let number = |name: &str| -> Result<Option<u64>, String> {
            env(name)
                .map(|v| {
                    v.trim()
                        .parse::<u64>()
                        .map_err(|_| format!("{name}=`{v}` is not a whole number"))
                })
                .transpose()
        };
        if let Some(index) = number("JOB_COMPLETION_INDEX")? {
            let count = number("SWEEP_SHARDS")?.ok_or_else(|| {
                "JOB_COMPLETION_INDEX is set (a Kubernetes Indexed Job) but SWEEP_SHARDS, the \
                 shard count (the Job's completions), is not"
                    .to_string()
            })?;
            return Shard::new(index, count, "JOB_COMPLETION_INDEX/SWEEP_SHARDS");
        }
        if let Some(id) = number("SLURM_ARRAY_TASK_ID")? {
            let min = number("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0);
            let count = number("SLURM_ARRAY_TASK_COUNT")?.ok_or_else(|| {
                "SLURM_ARRAY_TASK_ID is set but SLURM_ARRAY_TASK_COUNT is not".to_string()
            })?;
            let index = id.checked_sub(min).ok_or_else(|| {
                format!("SLURM_ARRAY_TASK_ID {id} is below SLURM_ARRAY_TASK_MIN {min}")
            })?;
            return Shard::new(index, count, "SLURM_ARRAY_TASK_ID/SLURM_ARRAY_TASK_COUNT");
        }
        Ok(Shard::ALL)
    }

    /// The cases of `total` this shard runs.
    pub fn cases(self, total: u64) -> Range<u64> {
        let at = |k: u64| (u128::from(k) * u128::from(total) / u128::from(self.count)) as u64;
        at(self.index)..at(self.index + 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env<'a>(vars: &'a [(&'a str, &'a str)]) -> impl Fn(&str) -> Option<String> + 'a {
        move |name| {
            vars.iter()
                .find(|(n, _)| *n == name)
                .map(|(_, v)| v.to_string())
        }
    }

    #[test]
    fn the_shards_cover_every_case_once() {
        for count in [1, 2, 7, 13] {
            let mut next = 0;
            for index in 0..count {
                let r = Shard { index, count }.cases(100);
                assert_eq!(r.start, next);
                next = r.end;
            }
            assert_eq!(next, 100);
        }
    }

    #[test]
    fn the_flag_beats_the_environment_and_each_engine_is_read() {
        let all = env(&[("SWEEP_SHARD", "1/4"), ("JOB_COMPLETION_INDEX", "2")]);
        assert_eq!(
            Shard::select(Some("3/5"), &all).unwrap(),
            Shard { index: 3, count: 5 }
        );
        assert_eq!(
            Shard::select(None, &all).unwrap(),
            Shard { index: 1, count: 4 }
        );
        let k8s = env(&[("JOB_COMPLETION_INDEX", "2"), ("SWEEP_SHARDS", "3")]);
        assert_eq!(
            Shard::select(None, &k8s).unwrap(),
            Shard { index: 2, count: 3 }
        );
        let slurm = env(&[
            ("SLURM_ARRAY_TASK_ID", "5"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
            ("SLURM_ARRAY_TASK_COUNT", "6"),
        ]);
        assert_eq!(
            Shard::select(None, &slurm).unwrap(),
            Shard { index: 4, count: 6 }
        );
        assert_eq!(Shard::select(None, env(&[])).unwrap(), Shard::ALL);
        let e = Shard::select(None, env(&[("JOB_COMPLETION_INDEX", "2")])).unwrap_err();
        assert!(e.contains("SWEEP_SHARDS"), "{e}");
    }

    #[test]
    fn an_index_out_of_range_is_refused_naming_it() {
        let e = Shard::parse("7/7", "--shard").unwrap_err();
        assert!(e.contains("7/7 is out of range"), "{e}");
        let e = Shard::parse("0/0", "--shard").unwrap_err();
        assert!(e.contains("0/0") && e.contains("at least 1"), "{e}");
        assert!(Shard::parse("x/2", "--shard").unwrap_err().contains("`x`"));
        let e = Shard::select(None, env(&[("SWEEP_SHARD", "4/2")])).unwrap_err();
        assert!(e.starts_with("SWEEP_SHARD: shard 4/2"), "{e}");
    }
}
