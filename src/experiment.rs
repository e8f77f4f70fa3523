//! Run plumbing shared by the experiments: command-line flags,
//! the results folder, `config.json` (the resolved configuration and seed),
//! `run.json` (command line, version, commit, threads, timings per stage)
//! and `results.csv` in long format, one row per observation:
//! `experiment,scene,n_patches,solver,bounce,spp,patch,metric,value`.

use crate::error::{Error, Result};
use crate::output::{owned, write_atomic, write_json, OutputDir, RunRecord, StagedDir};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

/// Flags every experiment takes.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ExperimentArgs {
    /// `--quick`: the setting for CI (well under a minute).
    pub quick: bool,
    /// `--out DIR`: results folder (default `results/<experiment>`).
    pub out: PathBuf,
    /// `--seed N`: master seed (default 1).
    pub seed: u64,
    /// `--scene S`: a scene file or built-in name, for the experiments that
    /// take any scene (`None`: the experiment's own default).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub scene: Option<String>,
}

impl ExperimentArgs {
    /// The `--quick` setting writing to `out`, seed 1, no scene: what the
    /// tests run.
    pub fn quick(out: impl Into<PathBuf>) -> Self {
        ExperimentArgs {
            quick: true,
            out: out.into(),
            seed: 1,
            scene: None,
        }
    }

    /// The configuration of this run: `quick()` with `--quick`, else `full()`.
    pub fn setting<C>(&self, quick: impl FnOnce() -> C, full: impl FnOnce() -> C) -> C {
        if self.quick {
            quick()
        } else {
            full()
        }
    }

    /// The scene asked for with `--scene`, or `default`.
    pub fn scene_or(&self, default: &str) -> String {
        self.scene.clone().unwrap_or_else(|| default.to_string())
    }
}

/// Parses `--quick`, `--out DIR`, `--seed N` and `--scene S` from the
/// process arguments: the one place an experiment's flags are read.
pub fn parse_args(name: &str) -> Result<ExperimentArgs> {
    parse_args_from(name, std::env::args().skip(1))
}

/// [`parse_args`] over given arguments (without the program name).
pub fn parse_args_from(
    name: &str,
    args: impl IntoIterator<Item = String>,
) -> Result<ExperimentArgs> {
    let mut a = ExperimentArgs {
        quick: false,
        out: PathBuf::from("results").join(name),
        seed: 1,
        scene: None,
    };
    let mut it = args.into_iter();
    while let Some(arg) = it.next() {
        match arg.as_str() {
            "--quick" => a.quick = true,
            "--out" => {
                a.out = it
                    .next()
                    .map(PathBuf::from)
                    .ok_or_else(|| Error::config("--out", "needs a folder"))?
            }
            "--seed" => {
                a.seed = it
                    .next()
                    .and_then(|s| s.parse().ok())
                    .ok_or_else(|| Error::config("--seed", "needs a non-negative integer"))?
            }
            "--scene" => {
                a.scene = Some(it.next().ok_or_else(|| {
                    Error::config("--scene", "needs a scene file or built-in name")
                })?)
            }
            other => {
                return Err(Error::config(
                    other,
                    format!("unknown flag; {name} takes --quick, --out DIR, --seed N (and --scene S where it says so)"),
                ))
            }
        }
    }
    Ok(a)
}

/// The `main` of every experiment: parses the flags (exit 2 on bad ones),
/// runs, prints the summary and where the results went (exit 1 on failure).
pub fn main_with<S>(
    name: &str,
    run: impl FnOnce(&ExperimentArgs) -> std::result::Result<S, Box<dyn std::error::Error>>,
    print: impl FnOnce(&S),
) {
    let args = match parse_args(name) {
        Ok(a) => a,
        Err(e) => {
            eprintln!("{name}: {e}");
            std::process::exit(2);
        }
    };
    if let Err(e) = crate::output::remove_temporaries_on_signal() {
        eprintln!("{name}: warning: {e}; an interrupted run may leave temporaries");
    }
    match run(&args) {
        Ok(s) => {
            print(&s);
            println!("results in {}", args.out.display());
        }
        Err(e) => {
            eprintln!("{name}: error: {e}");
            std::process::exit(1);
        }
    }
}

/// One observation of `results.csv`.
#[derive(Clone, Debug, Default)]
pub struct Row {
    /// Scene name.
    pub scene: String,
    /// Patch count (if the observation has one).
    pub n_patches: Option<usize>,
    /// Solver or method label.
    pub solver: String,
    /// Bounce k.
    pub bounce: Option<usize>,
    /// Samples per pixel or per patch.
    pub spp: Option<usize>,
    /// Patch index.
    pub patch: Option<usize>,
    /// What was measured.
    pub metric: String,
    /// Its value.
    pub value: f64,
}

/// A results folder being written: a staged folder beside `--out`
/// ([`OutputDir::stage`]) that replaces it whole in [`RunDir::finish`], so
/// an interrupted or failed run leaves the earlier results as they were
/// and no stale file of them beside the new ones.
pub struct RunDir {
    /// The folder to write into (the staged one until [`RunDir::finish`]).
    pub dir: PathBuf,
    staged: StagedDir,
    name: String,
    timings: BTreeMap<String, f64>,
    rows: Vec<Row>,
    start: Instant,
}

impl RunDir {
    /// Checks `--out` (absent, or a folder of an earlier run's files:
    /// [`owned::experiment`]), stages the new folder and writes
    /// `config.json` (the resolved config with the flags and seed).
    pub fn create<C: serde::Serialize>(
        name: &str,
        args: &ExperimentArgs,
        config: &C,
    ) -> Result<RunDir> {
        let staged = OutputDir::check("--out", &args.out, owned::experiment)?.stage()?;
        write_json(
            &staged.path().join("config.json"),
            &serde_json::json!({ "experiment": name, "args": args, "config": config }),
        )?;
        Ok(RunDir {
            dir: staged.path().to_path_buf(),
            staged,
            name: name.into(),
            timings: BTreeMap::new(),
            rows: Vec::new(),
            start: Instant::now(),
        })
    }

    /// Runs a stage and records its wall time under `stage`.
    pub fn time<T>(&mut self, stage: &str, f: impl FnOnce() -> T) -> T {
        let t0 = Instant::now();
        let out = f();
        *self.timings.entry(stage.into()).or_default() += t0.elapsed().as_secs_f64();
        out
    }

    /// Adds an observation.
    pub fn push(&mut self, row: Row) {
        self.rows.push(row);
    }

    /// The rows so far.
    pub fn rows(&self) -> &[Row] {
        &self.rows
    }

    /// Writes `results.csv` and `run.json` and puts the folder in place;
    /// returns where it is.
    pub fn finish(mut self) -> Result<PathBuf> {
        self.timings
            .insert("total".into(), self.start.elapsed().as_secs_f64());
        let opt = |x: Option<usize>| x.map_or(String::new(), |v| v.to_string());
        let mut csv =
            String::from("experiment,scene,n_patches,solver,bounce,spp,patch,metric,value\n");
        for r in &self.rows {
            csv.push_str(&format!(
                "{},{},{},{},{},{},{},{},{:e}\n",
                self.name,
                r.scene,
                opt(r.n_patches),
                r.solver,
                opt(r.bounce),
                opt(r.spp),
                opt(r.patch),
                r.metric,
                r.value
            ));
        }
        write_atomic(&self.dir.join("results.csv"), csv.as_bytes())?;
        write_json(
            &self.dir.join("run.json"),
            &RunRecord::current(self.timings.clone()),
        )?;
        let target = self.staged.target().to_path_buf();
        self.staged.commit()?;
        Ok(target)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_parse_into_the_args_the_experiments_read() {
        let words = ["--quick", "--scene", "furnace", "--seed", "7"].map(String::from);
        let a = parse_args_from("e01", words).unwrap();
        assert!(a.quick);
        assert_eq!(a.seed, 7);
        assert_eq!(a.scene_or("cornell"), "furnace");
        assert_eq!(a.out, PathBuf::from("results").join("e01"));
        let none = parse_args_from("e01", Vec::new()).unwrap();
        assert_eq!(none.scene_or("cornell"), "cornell");
        assert!(parse_args_from("e01", ["--scene".to_string()]).is_err());
        assert!(parse_args_from("e01", ["--bogus".to_string()]).is_err());
    }
}
