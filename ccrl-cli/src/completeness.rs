//! Which runs of a suite have finished, for `report --suite`: every planned
//! run folder is finished (it has `summary.json`), unfinished (a checkpoint
//! to resume from), failed (its Slurm log records a non-zero exit or a
//! cancellation) or missing (nothing to resume).
//!
//! Only files are read: whether a task is still running is Slurm's to say,
//! so an unfinished run is reported as such, with its log where one exists.

use crate::checkpoint;
use crate::config::ExperimentConfig;
use crate::slurm::{latest_log, TaskEnd, TaskLog};
use crate::suite::{plan, SuiteConfig};
use anyhow::Result;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The state of one planned run.
#[derive(Debug, Clone, PartialEq)]
pub enum RunState {
    /// `summary.json` is there.
    Finished,
    /// Not finished, and its log records a failure.
    Failed,
    /// Not finished, with a checkpoint, and no failure recorded.
    Unfinished,
    /// No checkpoint and no failure recorded: never started, or stopped
    /// before its first checkpoint.
    Missing,
}

/// One planned run of the suite and what its folder and log say.
#[derive(Debug, Clone)]
pub struct RunStatus {
    /// Its folder.
    pub dir: PathBuf,
    /// Its state.
    pub state: RunState,
    /// What a reader needs to know about it (checkpoint, exit status).
    pub detail: String,
    /// Its newest Slurm log, if any.
    pub log: Option<TaskLog>,
}

/// Every planned run of a suite with its state.
#[derive(Debug, Clone)]
pub struct Completeness {
    /// The suite's name.
    pub suite: String,
    /// The runs in plan order (line order of `slurm/runs.txt`).
    pub runs: Vec<RunStatus>,
}

impl Completeness {
    /// Looks at every run of the suite at `path` as planned under `dir`.
    pub fn check(dir: &Path, path: &Path, suite: &SuiteConfig) -> Result<Self> {
        let planned = plan(path, suite, dir)?;
        let runs = planned.iter().enumerate().map(|(i, p)| status(&p.out, latest_log(dir, i + 1))).collect();
        Ok(Self { suite: suite.name.clone(), runs })
    }

    /// Runs with `summary.json`.
    pub fn finished(&self) -> usize {
        self.runs.iter().filter(|r| r.state == RunState::Finished).count()
    }

    /// Whether every run has finished.
    pub fn is_complete(&self) -> bool {
        self.finished() == self.runs.len()
    }

    /// One line saying how many runs have finished.
    pub fn headline(&self) -> String {
        format!("{} of {} runs of suite {} finished", self.finished(), self.runs.len(), self.suite)
    }

    /// A Markdown section listing the runs that have not finished (empty when
    /// every run has).
    pub fn markdown(&self) -> String {
        if self.is_complete() {
            return String::new();
        }
        let mut md = format!(
            "\n## Not finished\n\n{}: the tables above hold the finished ones only. Submitting the suite again \
             resumes or reruns the others.\n\n| run | state | detail | Slurm log |\n|---|---|---|---|\n",
            self.headline()
        );
        for r in self.runs.iter().filter(|r| r.state != RunState::Finished) {
            let name = r.dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            let state = match r.state {
                RunState::Failed => "failed",
                RunState::Unfinished => "unfinished",
                _ => "missing",
            };
            let log = r.log.as_ref().map(|l| l.path.display().to_string()).unwrap_or_else(|| "—".into());
            let _ = writeln!(md, "| {name} | {state} | {} | {log} |", r.detail);
        }
        md
    }
}

/// The state of the run folder `dir` whose newest task log is `log`.
fn status(dir: &Path, log: Option<TaskLog>) -> RunStatus {
    let make = |state, detail: String| RunStatus { dir: dir.to_path_buf(), state, detail, log: log.clone() };
    if dir.join("summary.json").exists() {
        return make(RunState::Finished, String::new());
    }
    let resumable = checkpoint_note(dir);
    let failure = log.as_ref().filter(|l| l.failed()).map(|l| match l.end {
        TaskEnd::Exited(code) => format!("exit status {code}"),
        TaskEnd::Cancelled { time_limit: true } => "cancelled by Slurm at its time limit".into(),
        _ => "cancelled by Slurm".into(),
    });
    let ended = log.as_ref().filter(|l| l.end == TaskEnd::Exited(0)).map(|_| "task exited 0 without a summary");
    match (failure, resumable) {
        (Some(f), Some(c)) => make(RunState::Failed, format!("{f}; {c}")),
        (Some(f), None) => make(RunState::Failed, format!("{f}; no checkpoint, starts afresh")),
        (None, Some(c)) => make(RunState::Unfinished, ended.map_or(c.clone(), |e| format!("{e}; {c}"))),
        (None, None) if dir.exists() => make(RunState::Missing, "no checkpoint yet, starts afresh".into()),
        (None, None) => make(RunState::Missing, "not started".into()),
    }
}

/// "checkpoint at iteration k of N" for a folder with a checkpoint.
fn checkpoint_note(dir: &Path) -> Option<String> {
    let file = dir.join("checkpoint.json");
    if !file.exists() {
        return None;
    }
    let budget = ExperimentConfig::load(&dir.join("experiment.ron"))
        .ok()
        .and_then(|c| c.algorithm.stop().map(|s| s.max_iterations))
        .map_or(String::new(), |n| format!(" of {n}"));
    Some(match checkpoint::load_header(&file) {
        Ok(data) => format!("checkpoint at iteration {}{budget}", data.iteration()),
        Err(e) => format!("checkpoint unreadable ({e:#})"),
    })
}
