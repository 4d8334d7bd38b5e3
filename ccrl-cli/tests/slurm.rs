//! `suite --slurm` and `report --suite` without a Slurm: the written job
//! array and run list, the task script's choice between a fresh run, a
//! resume and nothing (run by bash with a stand-in binary), submission
//! through a stand-in `sbatch`, refused options and folders, and the
//! report's list of runs that have not finished. tests/slurm/run.sh runs the
//! same against a real Slurm.

mod common;

use common::{bin, temp_dir};
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::Output;

/// A CCAC run small enough to train in well under a second.
const TINY: &str = r#"(
    name: "tiny",
    system: CarFollowing(()),
    initial: UniformBox(low: [4.0, 5.0, 5.0], high: [6.0, 7.0, 7.0]),
    algorithm: Ccac((
        delta: 0.1, trajectories: 64, horizon: 10, chunk_size: 32, gamma: 0.98, eta: 10.0,
        penalty: Fixed(5.0), weighting: Relative,
        actor: (hidden: [4], activation: Relu), critic: (hidden: [4], activation: Relu),
        actor_lr: Constant(1e-3), critic_lr: Constant(1e-3),
        stop: (max_iterations: 3),
    )),
    evaluation: (trajectories: 200, reward_steps: 10, reward_trajectories: 20, chunk_size: 50),
    checkpoint_every: 1,
)"#;

fn suite_text(name: &str, runs: &str) -> String {
    format!(
        r#"(
    name: "{name}",
    runs: [{runs}],
    trajectory_plot: (state_index: 2, label: "gap", limit: Some(2.0), start: [5.0, 6.0, 6.0], simulations: 2, steps: 5),
)"#
    )
}

/// A folder with the tiny experiment twice (under two names) and a suite
/// of three runs over them.
fn setup(tag: &str) -> (PathBuf, PathBuf) {
    let dir = temp_dir(tag);
    std::fs::write(dir.join("a.ron"), TINY.replace("\"tiny\"", "\"tiny_a\"")).unwrap();
    std::fs::write(dir.join("b.ron"), TINY.replace("\"tiny\"", "\"tiny_b\"")).unwrap();
    let suite = dir.join("suite.ron");
    std::fs::write(
        &suite,
        suite_text("s", r#"(experiment: "a.ron", seeds: [0, 1]), (experiment: "b.ron", seeds: [0])"#),
    )
    .unwrap();
    (dir, suite)
}

/// An executable shell script at `path`.
fn script(path: &Path, body: &str) {
    std::fs::write(path, format!("#!/bin/sh\n{body}\n")).unwrap();
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o755)).unwrap();
}

fn slurm(suite: &Path, out: &Path, extra: &[&str]) -> Output {
    bin().arg("suite").arg(suite).arg("--slurm").arg("--out").arg(out).args(extra).output().unwrap()
}

/// The seed and the folder of a `ccrl-cli run ... --seed K --out FOLDER` line.
fn seed_and_folder(line: &str) -> (&str, &str) {
    let (_, tail) = line.rsplit_once(" --seed ").unwrap();
    tail.split_once(" --out ").unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn the_array_holds_one_task_per_unfinished_run_in_list_order() {
    let (dir, suite) = setup("slurm-files");
    let out = dir.join("out");
    let fake = dir.join("fake-ccrl");
    script(&fake, "exit 0");
    // The first run has finished: its task is left out of the array.
    std::fs::create_dir_all(out.join("tiny_a-seed0")).unwrap();
    std::fs::write(out.join("tiny_a-seed0/summary.json"), "{}").unwrap();
    let options = ["--partition", "long", "--time", "1-12:00:00", "--cpus-per-task", "2", "--mem", "4G"];
    let o =
        slurm(&suite, &out, &[&options[..], &["--array-parallel", "2", "--binary", fake.to_str().unwrap()]].concat());
    assert!(o.status.success(), "{}", stderr(&o));

    let runs = std::fs::read_to_string(out.join("slurm/runs.txt")).unwrap();
    let lines: Vec<&str> = runs.lines().collect();
    let list = bin().arg("suite").arg(&suite).arg("--out").arg(&out).arg("--list").output().unwrap();
    let listed: Vec<String> = String::from_utf8_lossy(&list.stdout).lines().map(String::from).collect();
    assert_eq!(lines.len(), 3, "{runs}");
    assert_eq!(listed.len(), 4, "three runs and the report: {listed:?}");
    for (line, listed) in lines.iter().zip(&listed) {
        // Same run, same seed, same folder as --list; absolute paths.
        let (seed, folder) = seed_and_folder(line);
        let (list_seed, list_folder) = seed_and_folder(listed);
        assert_eq!((seed, Path::new(folder).file_name()), (list_seed, Path::new(list_folder).file_name()));
        assert!(line.starts_with(&format!("{} run {}", fake.display(), dir.display())), "{line}");
        assert!(Path::new(&folder).is_absolute() && folder.starts_with(out.to_str().unwrap()), "{line}");
    }
    assert!(lines[0].ends_with("tiny_a-seed0") && lines[1].ends_with("tiny_b-seed0"), "seed-major order: {runs}");

    let sbatch = std::fs::read_to_string(out.join("slurm/suite.sbatch")).unwrap();
    for directive in [
        "#SBATCH --array=2-3%2\n".to_string(),
        "#SBATCH --partition=long\n".into(),
        "#SBATCH --time=1-12:00:00\n".into(),
        "#SBATCH --cpus-per-task=2\n".into(),
        "#SBATCH --mem=4G\n".into(),
        format!("#SBATCH --output={}/slurm/logs/run-%a-job-%A.log\n", out.display()),
    ] {
        assert!(sbatch.contains(&directive), "{directive} missing:\n{sbatch}");
    }
    let report = std::fs::read_to_string(out.join("slurm/report.sbatch")).unwrap();
    assert!(report.contains(&format!("exec {} report {} --suite {}", fake.display(), out.display(), suite.display())));
    assert!(out.join("slurm/logs").is_dir());

    // Once every run has finished there is no array left to submit.
    for name in ["tiny_a-seed1", "tiny_b-seed0"] {
        std::fs::create_dir_all(out.join(name)).unwrap();
        std::fs::write(out.join(name).join("summary.json"), "{}").unwrap();
    }
    let o = slurm(&suite, &out, &[]);
    assert!(o.status.success() && stderr(&o).contains("no array to submit"), "{}", stderr(&o));
    assert!(!out.join("slurm/suite.sbatch").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_task_runs_afresh_resumes_or_skips_at_task_time() {
    let (dir, suite) = setup("slurm-task");
    let out = dir.join("out");
    // A stand-in binary that records its arguments and fails on request.
    let calls = dir.join("calls.txt");
    let fake = dir.join("fake-ccrl");
    script(&fake, &format!("echo \"$@\" >> '{}'\nexit \"${{FAKE_EXIT:-0}}\"", calls.display()));
    let o = slurm(&suite, &out, &["--binary", fake.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let task = |id: &str, exit: &str| {
        let o = std::process::Command::new("bash")
            .arg(out.join("slurm/suite.sbatch"))
            .env("SLURM_ARRAY_TASK_ID", id)
            .env("FAKE_EXIT", exit)
            .output()
            .unwrap();
        (o.status.code(), String::from_utf8_lossy(&o.stdout).into_owned())
    };
    let recorded = || std::fs::read_to_string(&calls).unwrap_or_default();
    let run = out.join("tiny_b-seed0");

    // Task 2 is tiny_b at seed 0: a fresh run of its runs.txt line.
    let (code, log) = task("2", "0");
    assert_eq!(code, Some(0), "{log}");
    assert_eq!(recorded(), format!("run {} --seed 0 --out {}\n", dir.join("b.ron").display(), run.display()));
    assert!(log.contains("ccrl-task: exit status 0"), "{log}");
    // Its exit status is the task's, and the log records it.
    let (code, log) = task("2", "3");
    assert_eq!(code, Some(3));
    assert!(log.contains("ccrl-task: exit status 3"), "{log}");
    // With a checkpoint it resumes instead.
    std::fs::create_dir_all(&run).unwrap();
    std::fs::write(run.join("checkpoint.json"), "{}").unwrap();
    std::fs::write(&calls, "").unwrap();
    assert_eq!(task("2", "0").0, Some(0));
    assert_eq!(recorded(), format!("run --resume {}\n", run.display()));
    // Finished since the script was written: nothing to do.
    std::fs::write(run.join("summary.json"), "{}").unwrap();
    std::fs::write(&calls, "").unwrap();
    let (code, log) = task("2", "0");
    assert_eq!((code, recorded().as_str()), (Some(0), ""));
    assert!(log.contains("already finished"), "{log}");
    // A task id past the last run is an error, not a silent success.
    assert_eq!(task("9", "0").0, Some(2));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn submit_prints_the_job_ids_and_chains_the_report_after_the_array() {
    let (dir, suite) = setup("slurm-submit");
    let out = dir.join("out");
    let bin_dir = dir.join("bin");
    std::fs::create_dir_all(&bin_dir).unwrap();
    let calls = dir.join("sbatch-calls.txt");
    // A stand-in sbatch: the array gets 4242 (with a cluster name), the report 4243.
    script(
        &bin_dir.join("sbatch"),
        &format!(
            "echo \"$@\" >> '{c}'\nif grep -q dependency '{c}'; then echo 4243; else echo '4242;cluster'; fi",
            c = calls.display()
        ),
    );
    let path = format!("{}:{}", bin_dir.display(), std::env::var("PATH").unwrap());
    let o = bin()
        .arg("suite")
        .arg(&suite)
        .args(["--slurm", "--submit", "--after-report", "--out"])
        .arg(&out)
        .env("PATH", path)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(String::from_utf8_lossy(&o.stdout), "4242\n4243\n");
    let slurm = out.join("slurm");
    assert_eq!(
        std::fs::read_to_string(&calls).unwrap(),
        format!(
            "--parsable {}\n--parsable --dependency=afterany:4242 {}\n",
            slurm.join("suite.sbatch").display(),
            slurm.join("report.sbatch").display()
        )
    );
    // This binary, by absolute path, unless --binary says otherwise.
    let runs = std::fs::read_to_string(slurm.join("runs.txt")).unwrap();
    let me = std::fs::canonicalize(env!("CARGO_BIN_EXE_ccrl-cli")).unwrap();
    assert!(runs.lines().all(|l| l.starts_with(&format!("{} run ", me.display()))), "{runs}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_slurm_values_and_a_missing_sbatch_are_refused_before_any_file_is_written() {
    let (dir, suite) = setup("slurm-bad");
    let out = dir.join("out");
    for (args, named) in [
        (&["--time", "25:61"][..], "--time"),
        (&["--time", "1h"], "--time"),
        (&["--mem", "4GB"], "--mem"),
        (&["--mem", "lots"], "--mem"),
        (&["--partition", "long queue"], "--partition"),
        (&["--partition", ""], "--partition"),
        (&["--cpus-per-task", "0"], "--cpus-per-task"),
        (&["--array-parallel", "0"], "--array-parallel"),
        (&["--binary", "/no/such/ccrl-cli"], "--binary"),
    ] {
        let o = slurm(&suite, &out, args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(named), "{args:?}: {}", stderr(&o));
        assert!(!out.exists(), "{args:?} wrote files");
    }
    let o = bin()
        .arg("suite")
        .arg(&suite)
        .args(["--slurm", "--submit", "--out"])
        .arg(&out)
        .env("PATH", dir.join("empty"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("sbatch is not on PATH"), "{}", stderr(&o));
    assert!(!out.exists());
    // Options that only make sense with --slurm (or --submit) need it.
    let o = bin().arg("suite").arg(&suite).args(["--time", "10"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let o = bin().arg("suite").arg(&suite).args(["--slurm", "--after-report"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_folder_of_another_suite_is_refused() {
    let (dir, suite) = setup("slurm-other");
    let out = dir.join("out");
    assert!(slurm(&suite, &out, &[]).status.success());
    let other = dir.join("other.ron");
    std::fs::write(&other, suite_text("other", r#"(experiment: "a.ron", seeds: [5])"#)).unwrap();
    let runs_before = std::fs::read_to_string(out.join("slurm/runs.txt")).unwrap();
    let o = slurm(&other, &out, &[]);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(e.contains("holds suite \"s\"") && e.contains("not suite \"other\"") && e.contains("--out"), "{e}");
    assert_eq!(std::fs::read_to_string(out.join("slurm/runs.txt")).unwrap(), runs_before, "nothing rewritten");
    // The suite.ron a report leaves counts too.
    let reported = dir.join("reported");
    std::fs::create_dir_all(&reported).unwrap();
    std::fs::copy(&suite, reported.join("suite.ron")).unwrap();
    let o = slurm(&other, &reported, &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("holds suite \"s\""), "{}", stderr(&o));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn report_lists_failed_unfinished_and_missing_runs_and_can_require_all() {
    let dir = temp_dir("slurm-report");
    std::fs::write(dir.join("tiny.ron"), TINY).unwrap();
    let suite = dir.join("suite.ron");
    std::fs::write(&suite, suite_text("four", r#"(experiment: "tiny.ron", seeds: [0, 1, 2, 3])"#)).unwrap();
    let out = dir.join("out");
    let train = |seed: &str| {
        let folder = out.join(format!("tiny-seed{seed}"));
        let o = bin().arg("run").arg(dir.join("tiny.ron")).args(["--seed", seed, "--out"]).arg(&folder).output();
        assert!(o.unwrap().status.success());
        folder
    };
    train("0");
    // Seeds 1 and 2 were stopped after training (summary removed), seed 1's
    // task recorded a failure in its log (task 2: runs.txt's line 2); seed 3
    // never started.
    for seed in ["1", "2"] {
        std::fs::remove_file(train(seed).join("summary.json")).unwrap();
    }
    let logs = out.join("slurm/logs");
    std::fs::create_dir_all(&logs).unwrap();
    std::fs::write(logs.join("run-2-job-7.log"), "ccrl-task: run 2\nccrl-task: exit status 0\n").unwrap();
    std::fs::write(logs.join("run-2-job-12.log"), "ccrl-task: run 2\nerror: disk full\nccrl-task: exit status 1\n")
        .unwrap();

    let o = bin().arg("report").arg(&out).arg("--suite").arg(&suite).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let md = String::from_utf8_lossy(&o.stdout).into_owned();
    assert_eq!(std::fs::read_to_string(out.join("tables.md")).unwrap(), md);
    assert!(md.contains("1 of 4 runs of suite four finished"), "{md}");
    let newest = logs.join("run-2-job-12.log");
    for row in [
        format!("| tiny-seed1 | failed | exit status 1; checkpoint at iteration 3 of 3 | {} |", newest.display()),
        "| tiny-seed2 | unfinished | checkpoint at iteration 3 of 3 | — |".into(),
        "| tiny-seed3 | missing | not started | — |".into(),
    ] {
        assert!(md.contains(&row), "{row} missing:\n{md}");
    }
    assert!(!md.contains("| tiny-seed0 |"), "finished runs are not listed: {md}");
    let csv = std::fs::read_to_string(out.join("tables.csv")).unwrap();
    assert_eq!(csv.lines().nth(1).unwrap().split(',').nth(2), Some("1"), "the finished seed only: {csv}");

    let o = bin().arg("report").arg(&out).arg("--suite").arg(&suite).arg("--require-complete").output().unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("--require-complete: 1 of 4 runs"), "{}", stderr(&o));

    // Complete: no section, and --require-complete passes.
    let one = dir.join("one.ron");
    std::fs::write(&one, suite_text("one", r#"(experiment: "tiny.ron", seeds: [0])"#)).unwrap();
    let o = bin().arg("report").arg(&out).arg("--suite").arg(&one).arg("--require-complete").output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!String::from_utf8_lossy(&o.stdout).contains("Not finished"));

    // A folder without runs is an input error.
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let o = bin().arg("report").arg(&empty).arg("--suite").arg(&suite).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("no finished run folders"), "{}", stderr(&o));
    let _ = std::fs::remove_dir_all(&dir);
}
