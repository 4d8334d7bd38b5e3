//! Suites on a Slurm cluster: `ccrl-cli suite FILE --slurm` writes a job
//! array with one task per unfinished run and a report job to run after it,
//! submits both if asked, and reads the task logs back for `report`.
//!
//! What it writes under `DIR/slurm/`:
//! - `runs.txt`: line k is run k of the suite, the `ccrl-cli run` command
//!   `suite --list` prints, with absolute paths so a task runs from any
//!   working folder;
//! - `suite.sbatch`: the array; task k resumes run k from its checkpoint if
//!   its folder has one, and otherwise runs line k;
//! - `report.sbatch`: `ccrl-cli report DIR --suite FILE`;
//! - `suite.ron`: the suite the folder belongs to, so that another suite is
//!   not mixed into it;
//! - `logs/run-<k>-job-<id>.log`: the output of task k in job `id`.
//!
//! Slurm does the scheduling; nothing here waits for or watches jobs.

use crate::files::write_atomic;
use crate::run::InputError;
use crate::suite::{plan, SuiteConfig};
use anyhow::{Context, Result};
use std::path::{Path, PathBuf};
use std::process::Command;

/// The folder under a suite's output folder that holds the Slurm files.
pub const SLURM_DIR: &str = "slurm";
/// The task logs' folder, under [`SLURM_DIR`].
pub const LOG_DIR: &str = "logs";

/// Options of `suite --slurm`.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct SlurmArgs {
    /// Write a Slurm job array (DIR/slurm/suite.sbatch, one task per
    /// unfinished run) and a report job instead of running the suite here.
    #[arg(long, conflicts_with = "list")]
    pub slurm: bool,
    /// Slurm partition of every job.
    #[arg(long, requires = "slurm")]
    pub partition: Option<String>,
    /// Time limit of every task: MM, MM:SS, HH:MM:SS, D-HH, D-HH:MM or
    /// D-HH:MM:SS.
    #[arg(long, requires = "slurm")]
    pub time: Option<String>,
    /// CPUs of every task, which is also its thread count.
    #[arg(long, requires = "slurm", value_parser = clap::value_parser!(u32).range(1..))]
    pub cpus_per_task: Option<u32>,
    /// Memory of every task: an integer with an optional K, M, G or T suffix
    /// (megabytes without one).
    #[arg(long, requires = "slurm")]
    pub mem: Option<String>,
    /// Run at most this many tasks at once.
    #[arg(long, requires = "slurm", value_parser = clap::value_parser!(u32).range(1..))]
    pub array_parallel: Option<u32>,
    /// The ccrl-cli binary the jobs run [default: this one].
    #[arg(long, requires = "slurm", value_name = "PATH")]
    pub binary: Option<PathBuf>,
    /// Submit the array with sbatch and print its job id.
    #[arg(long, requires = "slurm")]
    pub submit: bool,
    /// Also submit the report job, to run once every task has ended
    /// (successfully or not); prints its job id on a second line.
    #[arg(long, requires = "submit")]
    pub after_report: bool,
}

/// Checks a Slurm time limit: `MM`, `MM:SS`, `HH:MM:SS`, `D-HH`, `D-HH:MM`
/// or `D-HH:MM:SS`, every field a number, minutes and seconds after the
/// first field below 60 and hours after a day count below 24.
pub fn check_time(time: &str) -> Result<()> {
    let bad = || {
        anyhow::anyhow!(
            "--time {time:?}: not a Slurm time limit; write MM, MM:SS, HH:MM:SS, D-HH, D-HH:MM or D-HH:MM:SS"
        )
    };
    let number = |s: &str| -> Result<u64> {
        if s.is_empty() || !s.bytes().all(|b| b.is_ascii_digit()) {
            return Err(bad());
        }
        s.parse().map_err(|_| bad())
    };
    let (days, clock) = match time.split_once('-') {
        Some((d, c)) => (Some(number(d)?), c),
        None => (None, time),
    };
    let fields = clock.split(':').map(number).collect::<Result<Vec<u64>>>()?;
    let first_bound = if days.is_some() { 24 } else { u64::MAX };
    if fields.len() > 3 || fields[0] >= first_bound || fields[1..].iter().any(|&f| f >= 60) {
        return Err(bad());
    }
    Ok(())
}

/// Checks a Slurm memory size: an integer with an optional K, M, G or T
/// suffix.
pub fn check_mem(mem: &str) -> Result<()> {
    let digits = mem.strip_suffix(|c: char| "KMGTkmgt".contains(c)).unwrap_or(mem);
    if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) || digits.parse::<u64>().is_err() {
        anyhow::bail!("--mem {mem:?}: not a Slurm memory size; write an integer with an optional K, M, G or T suffix");
    }
    Ok(())
}

/// Checks a partition name: not empty, no white space or control characters
/// (which would break the `#SBATCH` line).
pub fn check_partition(partition: &str) -> Result<()> {
    if partition.is_empty() || partition.chars().any(|c| c.is_whitespace() || c.is_control()) {
        anyhow::bail!("--partition {partition:?}: a partition name must be non-empty, without spaces");
    }
    Ok(())
}

impl SlurmArgs {
    /// Refuses values Slurm would reject, before anything is written.
    pub fn validate(&self) -> Result<()> {
        if let Some(t) = &self.time {
            check_time(t)?;
        }
        if let Some(m) = &self.mem {
            check_mem(m)?;
        }
        if let Some(p) = &self.partition {
            check_partition(p)?;
        }
        Ok(())
    }

    /// The `#SBATCH` lines every job shares.
    fn resources(&self) -> String {
        let mut lines = String::new();
        let mut add = |name: &str, value: Option<String>| {
            if let Some(v) = value {
                lines.push_str(&format!("#SBATCH --{name}={v}\n"));
            }
        };
        add("partition", self.partition.clone());
        add("time", self.time.clone());
        add("cpus-per-task", self.cpus_per_task.map(|c| c.to_string()));
        add("mem", self.mem.clone());
        lines
    }
}

/// `ccrl-cli suite FILE --slurm`: writes the job array for the unfinished
/// runs of the suite at `path` (and the report job), and submits them if
/// asked.
pub fn write_suite(path: &Path, out: Option<PathBuf>, args: &SlurmArgs) -> Result<()> {
    args.validate().map_err(InputError)?;
    if args.submit && !on_path("sbatch") {
        return Err(InputError(anyhow::anyhow!(
            "--submit: sbatch is not on PATH; run this on a Slurm login node, or leave out --submit and submit \
             the written scripts with sbatch there"
        ))
        .into());
    }
    let suite = SuiteConfig::load(path).map_err(InputError)?;
    let path = absolute(path)?;
    let out = absolute(&out.unwrap_or_else(|| Path::new("results").join(&suite.name)))?;
    check_folder(&out, &suite, &path).map_err(InputError)?;
    let binary = binary(args).map_err(InputError)?;
    let planned = plan(&path, &suite, &out).map_err(InputError)?;

    let mut runs = String::new();
    for p in &planned {
        let line = [quote(&binary)?, "run".into(), quote(&p.experiment)?, "--seed".into(), p.seed.to_string()];
        runs.push_str(&format!("{} --out {}\n", line.join(" "), quote(&p.out)?));
    }
    // Task ids are line numbers of runs.txt, 1-based as `sed -n Np` counts.
    let pending: Vec<usize> =
        planned.iter().enumerate().filter(|(_, p)| !p.out.join("summary.json").exists()).map(|(i, _)| i + 1).collect();

    let slurm = out.join(SLURM_DIR);
    std::fs::create_dir_all(slurm.join(LOG_DIR)).with_context(|| format!("cannot create {}", slurm.display()))?;
    let stored = ron::ser::to_string_pretty(&suite, ron::ser::PrettyConfig::default())?;
    write_atomic(&slurm.join("suite.ron"), stored.as_bytes())?;
    write_atomic(&slurm.join("runs.txt"), runs.as_bytes())?;
    let report = report_script(&suite.name, args, &binary, &out, &path)?;
    write_atomic(&slurm.join("report.sbatch"), report.as_bytes())?;
    let array = slurm.join("suite.sbatch");
    if pending.is_empty() {
        // A stale array would only start tasks that find their run finished.
        let _ = std::fs::remove_file(&array);
        eprintln!("every run of suite {} in {} is finished: no array to submit", suite.name, out.display());
    } else {
        write_atomic(&array, array_script(&suite.name, args, &pending, &slurm)?.as_bytes())?;
        eprintln!(
            "wrote {} ({} of {} runs to do) and {}",
            array.display(),
            pending.len(),
            planned.len(),
            slurm.join("runs.txt").display()
        );
    }
    if args.submit {
        submit(&array, &slurm.join("report.sbatch"), pending.len(), args.after_report)?;
    } else if !pending.is_empty() {
        eprintln!("submit it with: sbatch {}", array.display());
    }
    Ok(())
}

/// Submits the array (if there is work) and, with `after_report`, the report
/// job after it; prints the job ids on stdout, one per line.
fn submit(array: &Path, report: &Path, tasks: usize, after_report: bool) -> Result<()> {
    let mut dependency = None;
    if tasks > 0 {
        let id = sbatch(&[array.as_os_str()])?;
        eprintln!("submitted job array {id} ({tasks} task{})", if tasks == 1 { "" } else { "s" });
        println!("{id}");
        dependency = Some(format!("--dependency=afterany:{id}"));
    }
    if after_report {
        let mut args = vec![report.as_os_str()];
        // Without tasks to wait for the report can start at once.
        if let Some(d) = &dependency {
            args.insert(0, d.as_ref());
        }
        let id = sbatch(&args)?;
        eprintln!("submitted report job {id}, to run after the array");
        println!("{id}");
    }
    Ok(())
}

/// Runs `sbatch --parsable ARGS` and returns the job id it prints
/// (`id` or `id;cluster`).
fn sbatch(args: &[&std::ffi::OsStr]) -> Result<String> {
    let shown = args.iter().map(|a| a.to_string_lossy()).collect::<Vec<_>>().join(" ");
    let output = Command::new("sbatch").arg("--parsable").args(args).output().context("cannot run sbatch")?;
    let stdout = String::from_utf8_lossy(&output.stdout);
    if !output.status.success() {
        anyhow::bail!("sbatch {shown} failed ({}): {}", output.status, String::from_utf8_lossy(&output.stderr).trim());
    }
    let id = stdout.trim().split(';').next().unwrap_or_default();
    if id.is_empty() || !id.bytes().all(|b| b.is_ascii_digit()) {
        anyhow::bail!("sbatch {shown} printed {:?}, not a job id", stdout.trim());
    }
    Ok(id.to_string())
}

/// The array script: task k picks line k of runs.txt and, at run time,
/// resumes that run from its checkpoint if it has one (a task killed or
/// failed earlier) or skips it if it has finished since the script was
/// written.
fn array_script(name: &str, args: &SlurmArgs, pending: &[usize], slurm: &Path) -> Result<String> {
    let mut array = compress(pending);
    if let Some(k) = args.array_parallel {
        array.push_str(&format!("%{k}"));
    }
    let log = slurm.join(LOG_DIR).join("run-%a-job-%A.log");
    Ok(format!(
        r#"#!/bin/bash
# Suite {name}: one task per run not finished when this was written, by
# `ccrl-cli suite --slurm`. Task k runs line k of runs.txt, or resumes that
# run from its checkpoint; a failed or cancelled task leaves it resumable, so
# submitting again (or writing this anew) does only what is missing.
#SBATCH --job-name=ccrl-{name}
#SBATCH --array={array}
#SBATCH --output={log}
{resources}set -u
task=${{SLURM_ARRAY_TASK_ID:?submit this script with sbatch}}
runs={runs}
line=$(sed -n "${{task}}p" "$runs")
if [ -z "$line" ]; then
    echo "ccrl-task: $runs has no line $task" >&2
    exit 2
fi
# The line is a shell-quoted command: binary, run, ..., --out FOLDER.
eval "set -- $line"
out=${{!#}}
# One thread per CPU Slurm gave the task, unless the caller chose.
export RAYON_NUM_THREADS=${{RAYON_NUM_THREADS:-${{SLURM_CPUS_PER_TASK:-1}}}}
echo "ccrl-task: run $task: $out on $(hostname) at $(date -u +%Y-%m-%dT%H:%M:%SZ)"
if [ -f "$out/summary.json" ]; then
    echo "ccrl-task: already finished"
    status=0
elif [ -f "$out/checkpoint.json" ]; then
    "$1" run --resume "$out"
    status=$?
else
    "$@"
    status=$?
fi
echo "ccrl-task: exit status $status"
exit $status
"#,
        log = path_str(&log)?,
        resources = args.resources(),
        runs = quote(&slurm.join("runs.txt"))?,
    ))
}

/// The report job's script.
fn report_script(name: &str, args: &SlurmArgs, binary: &Path, out: &Path, suite: &Path) -> Result<String> {
    let log = out.join(SLURM_DIR).join(LOG_DIR).join("report-job-%j.log");
    Ok(format!(
        "#!/bin/bash\n# Merges whatever runs of suite {name} have finished; lists the others.\n\
         #SBATCH --job-name=ccrl-{name}-report\n#SBATCH --output={log}\n{resources}\
         export RAYON_NUM_THREADS=${{RAYON_NUM_THREADS:-${{SLURM_CPUS_PER_TASK:-1}}}}\n\
         exec {binary} report {out} --suite {suite}\n",
        log = path_str(&log)?,
        resources = args.resources(),
        binary = quote(binary)?,
        out = quote(out)?,
        suite = quote(suite)?,
    ))
}

/// Sorted task ids as a Slurm array range list: `1-3,5,7-8`.
fn compress(ids: &[usize]) -> String {
    let mut parts: Vec<String> = Vec::new();
    let mut i = 0;
    while i < ids.len() {
        let start = ids[i];
        while i + 1 < ids.len() && ids[i + 1] == ids[i] + 1 {
            i += 1;
        }
        parts.push(if ids[i] == start { start.to_string() } else { format!("{start}-{}", ids[i]) });
        i += 1;
    }
    parts.join(",")
}

/// Refuses an output folder that belongs to another suite, or whose path
/// cannot stand in an `#SBATCH --output` line.
fn check_folder(out: &Path, suite: &SuiteConfig, file: &Path) -> Result<()> {
    let text = path_str(out)?;
    if text.chars().any(|c| c.is_whitespace() || c.is_control() || c == '%') {
        anyhow::bail!("--out {text:?}: Slurm log paths cannot hold spaces or '%'; choose another folder");
    }
    for stored in [out.join(SLURM_DIR).join("suite.ron"), out.join("suite.ron")] {
        if !stored.exists() {
            continue;
        }
        let other = SuiteConfig::load(&stored).with_context(|| {
            format!("{} holds a suite file that cannot be read; choose another --out", out.display())
        })?;
        if other.name != suite.name {
            anyhow::bail!(
                "{} holds suite {:?} (see {}), not suite {:?} of {}; choose another --out",
                out.display(),
                other.name,
                stored.display(),
                suite.name,
                file.display()
            );
        }
    }
    Ok(())
}

/// The binary the jobs run: `--binary` or this process's own, absolute.
fn binary(args: &SlurmArgs) -> Result<PathBuf> {
    match &args.binary {
        Some(b) => {
            let abs = absolute(b)?;
            if !abs.is_file() {
                anyhow::bail!("--binary {}: no such file", b.display());
            }
            Ok(abs)
        }
        None => std::env::current_exe().context("cannot find this ccrl-cli binary's path; pass --binary PATH"),
    }
}

fn absolute(path: &Path) -> Result<PathBuf> {
    std::path::absolute(path).with_context(|| format!("cannot make {} absolute", path.display()))
}

fn path_str(path: &Path) -> Result<&str> {
    path.to_str().with_context(|| format!("{}: Slurm scripts need paths in UTF-8", path.display()))
}

/// A path quoted for the shell.
fn quote(path: &Path) -> Result<String> {
    let text = path_str(path)?;
    Ok(shlex::try_quote(text).with_context(|| format!("{text:?} cannot be quoted for the shell"))?.into_owned())
}

/// Whether an executable named `program` is in a folder of `PATH`.
fn on_path(program: &str) -> bool {
    let Some(paths) = std::env::var_os("PATH") else { return false };
    std::env::split_paths(&paths).any(|dir| is_executable(&dir.join(program)))
}

#[cfg(unix)]
fn is_executable(path: &Path) -> bool {
    use std::os::unix::fs::PermissionsExt;
    path.metadata().is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
}

#[cfg(not(unix))]
fn is_executable(path: &Path) -> bool {
    path.is_file()
}

/// How a task's log says it ended.
#[derive(Debug, Clone, PartialEq)]
pub enum TaskEnd {
    /// The task script recorded the run's exit status.
    Exited(i32),
    /// Slurm cancelled the task (by `scancel`, or at its time limit).
    Cancelled {
        /// Cancelled at the time limit.
        time_limit: bool,
    },
    /// Nothing recorded: still running, or killed without notice.
    Unknown,
}

/// The newest Slurm log of one run.
#[derive(Debug, Clone, PartialEq)]
pub struct TaskLog {
    /// The log file.
    pub path: PathBuf,
    /// The job it belongs to.
    pub job: u64,
    /// How the task ended, as far as the log tells.
    pub end: TaskEnd,
}

impl TaskLog {
    /// Whether the log records a failure (non-zero exit or cancellation).
    pub fn failed(&self) -> bool {
        matches!(self.end, TaskEnd::Cancelled { .. }) || matches!(self.end, TaskEnd::Exited(c) if c != 0)
    }
}

/// The log of the newest job's task for run `index` (1-based, the line of
/// runs.txt) under `dir/slurm/logs/`, if any.
pub fn latest_log(dir: &Path, index: usize) -> Option<TaskLog> {
    let logs = dir.join(SLURM_DIR).join(LOG_DIR);
    let prefix = format!("run-{index}-job-");
    let (job, path) = std::fs::read_dir(&logs)
        .ok()?
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let name = e.file_name().into_string().ok()?;
            let job: u64 = name.strip_prefix(&prefix)?.strip_suffix(".log")?.parse().ok()?;
            Some((job, e.path()))
        })
        .max_by_key(|(job, _)| *job)?;
    let text = std::fs::read(&path).ok()?;
    Some(TaskLog { end: task_end(&String::from_utf8_lossy(&text)), path, job })
}

/// Reads the end of a task from its log: the task script's last exit status
/// line, or Slurm's cancellation notice (which wins: the script's status
/// after a cancellation is only the signal's).
fn task_end(text: &str) -> TaskEnd {
    let mut end = TaskEnd::Unknown;
    for line in text.lines() {
        if line.contains("*** JOB") && line.contains("CANCELLED") {
            return TaskEnd::Cancelled { time_limit: line.contains("TIME LIMIT") };
        }
        if let Some(code) = line.strip_prefix("ccrl-task: exit status ").and_then(|c| c.trim().parse().ok()) {
            end = TaskEnd::Exited(code);
        }
    }
    end
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slurm_time_formats_are_accepted_and_others_refused() {
        for ok in ["30", "30:00", "12:30:00", "2-12", "2-12:30", "2-12:30:15", "0", "120"] {
            assert!(check_time(ok).is_ok(), "{ok}");
        }
        for bad in ["", "1h", "12:60", "1:2:3:4", "2-24", "-12", "2-", "12:30:60", "1.5", " 30", "2-1-3", "a:00"] {
            let e = check_time(bad).unwrap_err().to_string();
            assert!(e.contains("--time") && e.contains("D-HH:MM:SS"), "{bad}: {e}");
        }
    }

    #[test]
    fn memory_is_an_integer_with_an_optional_unit() {
        for ok in ["4000", "4G", "512M", "1T", "64k", "0"] {
            assert!(check_mem(ok).is_ok(), "{ok}");
        }
        for bad in ["", "G", "4GB", "4.5G", "-4G", "four", "4 G"] {
            assert!(check_mem(bad).unwrap_err().to_string().contains("--mem"), "{bad}");
        }
    }

    #[test]
    fn partitions_with_spaces_or_empty_are_refused() {
        assert!(check_partition("gpu-long").is_ok());
        for bad in ["", "a b", "cpu\n", "\t"] {
            assert!(check_partition(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn task_ids_compress_into_ranges() {
        assert_eq!(compress(&[1, 2, 3, 5, 7, 8]), "1-3,5,7-8");
        assert_eq!(compress(&[4]), "4");
        assert_eq!(compress(&[1, 3]), "1,3");
    }

    #[test]
    fn a_log_tells_exit_status_and_cancellation() {
        assert_eq!(task_end("ccrl-task: run 1\nccrl-task: exit status 0\n"), TaskEnd::Exited(0));
        assert_eq!(task_end("ccrl-task: run 1\nerror: boom\nccrl-task: exit status 1\n"), TaskEnd::Exited(1));
        let cancelled = "ccrl-task: run 2\nslurmstepd: error: *** JOB 12 ON vm CANCELLED AT 2024-01-01T00:00:00 ***\n\
                         ccrl-task: exit status 143\n";
        assert_eq!(task_end(cancelled), TaskEnd::Cancelled { time_limit: false });
        let timeout = "slurmstepd: error: *** JOB 3 ON n1 CANCELLED AT 2024-01-01T00:00:00 DUE TO TIME LIMIT ***\n";
        assert_eq!(task_end(timeout), TaskEnd::Cancelled { time_limit: true });
        assert_eq!(task_end("ccrl-task: run 3\ntraining...\n"), TaskEnd::Unknown);
    }
}
