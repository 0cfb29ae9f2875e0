//! Shared helpers of the command-line tests: run the real binary on real files, and
//! independent oracles to compare its answers with.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use serde_json::{Value, json};

/// Runs `apprentice` with `args` and returns its output.
/// A valid 3-state, 2-action MDP file, for tests that break one field at a time.
pub fn valid_mdp() -> Value {
    json!({
        "states": 3, "actions": 2, "discount": 0.9,
        "initial": [1.0, 0.0, 0.0],
        "transitions": [
            [0, 0, 1, 0.7], [0, 0, 0, 0.3], [0, 1, 2, 1.0],
            [1, 0, 1, 1.0], [1, 1, 0, 1.0],
            [2, 0, 2, 1.0], [2, 1, 1, 0.5], [2, 1, 2, 0.5]
        ],
        "features": [[1, 0], [0, 1], [0, 0]],
        "reward_weights": [0.5, -0.5]
    })
}

pub fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_apprentice")).args(args).output().expect("the binary runs")
}

/// `apprentice` run with its address space limited to `kib` KiB (`ulimit -v`, one of the
/// limits the binary's memory checks read).
pub fn run_limited(kib: u64, args: &[&str]) -> Output {
    Command::new("sh")
        .arg("-c")
        .arg(format!("ulimit -v {kib} && exec \"$0\" \"$@\""))
        .arg(env!("CARGO_BIN_EXE_apprentice"))
        .args(args)
        .output()
        .expect("sh runs")
}

/// Runs `apprentice`, expecting success, and returns stdout.
#[track_caller]
pub fn run_ok(args: &[&str]) -> String {
    let out = run(args);
    assert!(out.status.success(), "apprentice {args:?} failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).expect("utf-8 stdout")
}

/// Runs `apprentice`, expecting a clean input error: exit code 2, one line on stderr
/// that contains every `needle`, nothing on stdout, and no panic.
#[track_caller]
pub fn check_input_error(args: &[&str], needles: &[&str]) {
    let out = run(args);
    check_refused(&out, &format!("apprentice {args:?}"), needles);
    assert!(out.stdout.is_empty(), "stdout not empty: {}", String::from_utf8_lossy(&out.stdout));
}

/// The stderr half of [`check_input_error`], for a run made by the caller (whose stdout
/// may be a file): exit code 2, one line on stderr containing every `needle`, no panic.
/// `what` names the run in the messages.
#[track_caller]
pub fn check_refused(out: &Output, what: &str, needles: &[&str]) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{what}: expected exit 2, stderr: {stderr}");
    assert!(!stderr.contains("panicked"), "{what} panicked: {stderr}");
    assert_eq!(stderr.trim_end().lines().count(), 1, "expected a one-line error, got: {stderr}");
    for needle in needles {
        assert!(stderr.contains(needle), "stderr {stderr:?} does not mention {needle:?}");
    }
}

/// A scratch directory removed at the end of the test.
pub fn scratch() -> tempfile::TempDir {
    tempfile::tempdir().expect("a temporary directory")
}

/// Writes `text` to `dir/name` and returns the path as a string.
pub fn write(dir: &Path, name: &str, text: &str) -> String {
    let path: PathBuf = dir.join(name);
    std::fs::write(&path, text).expect("write test file");
    path.to_str().expect("utf-8 path").to_owned()
}

/// A random MDP file (JSON value) with `n` states, `m` actions and `k` features: each
/// `(s, a)` row has 1 to 4 successors with random probabilities; features uniform in
/// `[0, 1]`; weights uniform in `[-1, 1]`.
pub fn random_mdp(seed: u64, n: usize, m: usize, k: usize, gamma: f64) -> Value {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut transitions = Vec::new();
    for s in 0..n {
        for a in 0..m {
            let count = rng.random_range(1..=4.min(n));
            let raw: Vec<f64> = (0..count).map(|_| rng.random::<f64>() + 0.05).collect();
            let total: f64 = raw.iter().sum();
            for p in raw {
                transitions.push(json!([s, a, rng.random_range(0..n), p / total]));
            }
        }
    }
    let mut initial: Vec<f64> = (0..n).map(|_| rng.random::<f64>()).collect();
    let total: f64 = initial.iter().sum();
    initial.iter_mut().for_each(|x| *x /= total);
    let features: Vec<Vec<f64>> = (0..n).map(|_| (0..k).map(|_| rng.random::<f64>()).collect()).collect();
    let weights: Vec<f64> = (0..k).map(|_| rng.random_range(-1.0..1.0)).collect();
    json!({
        "states": n, "actions": m, "discount": gamma, "initial": initial,
        "transitions": transitions, "features": features, "reward_weights": weights,
    })
}

/// The MDP of a JSON file, as dense arrays: `p[s][a][s']`, `r[s]`, `gamma`, `initial`.
pub struct DenseMdp {
    pub p: Vec<Vec<Vec<f64>>>,
    pub r: Vec<f64>,
    pub gamma: f64,
    pub initial: Vec<f64>,
}

/// Reads a JSON MDP file by hand (not through the crate under test).
pub fn dense(file: &Value, weights: &[f64]) -> DenseMdp {
    let n = file["states"].as_u64().unwrap() as usize;
    let m = file["actions"].as_u64().unwrap() as usize;
    let mut p = vec![vec![vec![0.0; n]; m]; n];
    for row in file["transitions"].as_array().unwrap() {
        let row = row.as_array().unwrap();
        let (s, a, next) =
            (row[0].as_u64().unwrap() as usize, row[1].as_u64().unwrap() as usize, row[2].as_u64().unwrap() as usize);
        p[s][a][next] += row[3].as_f64().unwrap();
    }
    let r = file["features"]
        .as_array()
        .unwrap()
        .iter()
        .map(|row| row.as_array().unwrap().iter().zip(weights).map(|(f, w)| f.as_f64().unwrap() * w).sum())
        .collect();
    let initial = file["initial"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    DenseMdp { p, r, gamma: file["discount"].as_f64().unwrap(), initial }
}

/// `V*` by the linear program of Bellman's equations (Manne, 1960), solved with
/// Clarabel: minimise `sum_s V(s)` subject to `V(s) >= r(s) + gamma sum_s' P(s'|s,a) V(s')`
/// for every `(s, a)`. Its unique solution is `V*`.
pub fn lp_optimal_values(mdp: &DenseMdp) -> Vec<f64> {
    use clarabel::algebra::CscMatrix;
    use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus};
    let n = mdp.r.len();
    let m = mdp.p[0].len();
    // Rows (s, a): -(V(s) - gamma P_sa V) + slack = -r(s), slack >= 0.
    let mut triplets: Vec<(usize, usize, f64)> = Vec::new();
    let mut b = Vec::new();
    for s in 0..n {
        for a in 0..m {
            let row = s * m + a;
            for (next, &pr) in mdp.p[s][a].iter().enumerate() {
                let coeff = f64::from(u8::from(next == s)) - mdp.gamma * pr;
                if coeff != 0.0 {
                    triplets.push((row, next, -coeff));
                }
            }
            b.push(-mdp.r[s]);
        }
    }
    // Column-compressed A.
    let mut cols: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n];
    for (row, col, v) in triplets {
        cols[col].push((row, v));
    }
    let (mut colptr, mut rowval, mut nzval) = (vec![0], Vec::new(), Vec::new());
    for col in &mut cols {
        col.sort_by_key(|e| e.0);
        for &(row, v) in col.iter() {
            rowval.push(row);
            nzval.push(v);
        }
        colptr.push(rowval.len());
    }
    let a = CscMatrix::new(n * m, n, colptr, rowval, nzval);
    let p = CscMatrix::zeros((n, n));
    let q = vec![1.0; n];
    let settings = DefaultSettings {
        verbose: false,
        tol_gap_abs: 1e-12,
        tol_gap_rel: 1e-12,
        tol_feas: 1e-12,
        max_iter: 500,
        ..DefaultSettings::default()
    };
    let cones = [NonnegativeConeT(n * m)];
    let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings).expect("lp set up");
    solver.solve();
    assert!(
        matches!(solver.solution.status, SolverStatus::Solved | SolverStatus::AlmostSolved),
        "lp status {:?}",
        solver.solution.status
    );
    solver.solution.x.clone()
}

/// `max_i |x_i - y_i| / max(1, max_i |y_i|)`.
pub fn relative_error(x: &[f64], y: &[f64]) -> f64 {
    assert_eq!(x.len(), y.len());
    let scale = y.iter().fold(1.0f64, |m, v| m.max(v.abs()));
    x.iter().zip(y).fold(0.0f64, |m, (a, b)| m.max((a - b).abs())) / scale
}

/// Solves the dense system `a x = b` by Gaussian elimination with partial pivoting.
pub fn dense_solve(mut a: Vec<Vec<f64>>, mut b: Vec<f64>) -> Vec<f64> {
    let n = b.len();
    for col in 0..n {
        let pivot = (col..n).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs())).unwrap();
        a.swap(col, pivot);
        b.swap(col, pivot);
        let (top, bottom) = a.split_at_mut(col + 1);
        let pivot_row = &top[col];
        for (offset, row) in bottom.iter_mut().enumerate() {
            let f = row[col] / pivot_row[col];
            if f != 0.0 {
                row.iter_mut().zip(pivot_row).skip(col).for_each(|(x, p)| *x -= f * p);
                b[col + 1 + offset] -= f * b[col];
            }
        }
    }
    let mut x = vec![0.0; n];
    for row in (0..n).rev() {
        let s: f64 = (row + 1..n).map(|c| a[row][c] * x[c]).sum();
        x[row] = (b[row] - s) / a[row][row];
    }
    x
}

/// Exact feature expectations of a deterministic policy, by a dense solve of
/// `(I - gamma P_pi^T) d = D` and `mu = Phi^T d` (Eq. 4), independent of mdp-core.
pub fn dense_feature_expectations(file: &Value, policy: &[usize]) -> Vec<f64> {
    let m = file["actions"].as_u64().unwrap() as usize;
    let rows: Vec<Vec<f64>> = policy.iter().map(|&a| (0..m).map(|b| f64::from(u8::from(a == b))).collect()).collect();
    dense_feature_expectations_stochastic(file, &rows)
}

/// The same for a stochastic policy given as one row of action probabilities per state.
pub fn dense_feature_expectations_stochastic(file: &Value, policy: &[Vec<f64>]) -> Vec<f64> {
    let k = file["features"][0].as_array().unwrap().len();
    let mdp = dense(file, &vec![0.0; k]);
    let n = mdp.initial.len();
    let mut a = vec![vec![0.0; n]; n];
    for (s, row) in policy.iter().enumerate() {
        a[s][s] += 1.0;
        for (act, &pa) in row.iter().enumerate() {
            for (next, &p) in mdp.p[s][act].iter().enumerate() {
                a[next][s] -= mdp.gamma * pa * p;
            }
        }
    }
    let d = dense_solve(a, mdp.initial.clone());
    let phi = file["features"].as_array().unwrap();
    (0..k).map(|j| (0..n).map(|s| d[s] * phi[s][j].as_f64().unwrap()).sum()).collect()
}

/// A JSON array of numbers as a vector.
pub fn floats(v: &Value) -> Vec<f64> {
    v.as_array().expect("an array").iter().map(|x| x.as_f64().expect("a number")).collect()
}

/// A JSON array of integers as a vector.
pub fn indices(v: &Value) -> Vec<usize> {
    v.as_array().expect("an array").iter().map(|x| x.as_u64().expect("an integer") as usize).collect()
}

/// `||x - y||_2`.
pub fn distance(x: &[f64], y: &[f64]) -> f64 {
    x.iter().zip(y).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt()
}

/// `apprentice ARGS...` started with its output discarded, and `TMPDIR` set if given.
#[cfg(unix)]
pub fn spawn_quiet(args: &[&str], tmpdir: Option<&std::path::Path>) -> std::process::Child {
    let mut command = std::process::Command::new(env!("CARGO_BIN_EXE_apprentice"));
    command.args(args).stdout(std::process::Stdio::null()).stderr(std::process::Stdio::null());
    if let Some(dir) = tmpdir {
        command.env("TMPDIR", dir);
    }
    command.spawn().unwrap()
}

/// Sends `signal` to the process `pid`.
#[cfg(unix)]
pub fn kill(signal: rustix::process::Signal, pid: u32) {
    let pid = rustix::process::Pid::from_raw(pid as i32).expect("a child's pid is positive");
    rustix::process::kill_process(pid, signal).expect("the signal is sent");
}

/// SIGTERM while `apprentice ARGS --out FIFO` writes into a FIFO that nobody reads: the
/// finished output waits in a private directory of `$TMPDIR` (`dir/tmp`) while opening
/// the FIFO blocks, for ever, so the signal always arrives during the write. Checks that
/// the directory is removed and that the process ends by the signal.
#[cfg(unix)]
pub fn check_signal_during_fifo_write(dir: &Path, args: &[&str]) {
    use std::os::unix::process::ExitStatusExt;
    let tmpdir = dir.join("tmp");
    std::fs::create_dir(&tmpdir).unwrap();
    let fifo = dir.join("out.fifo");
    assert!(Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    let args: Vec<&str> = args.iter().copied().chain(["--out", fifo.to_str().unwrap()]).collect();
    let mut child = spawn_quiet(&args, Some(&tmpdir));
    let entries = || std::fs::read_dir(&tmpdir).unwrap().map(|e| e.unwrap().path()).collect::<Vec<_>>();
    let written = || entries().iter().any(|d| std::fs::metadata(d.join("out.fifo")).is_ok_and(|m| m.len() > 0));
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
    while !written() {
        assert!(child.try_wait().unwrap().is_none(), "apprentice {args:?} ended without a reader of its FIFO");
        assert!(std::time::Instant::now() < deadline, "no file in a private directory: {:?}", entries());
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    kill(rustix::process::Signal::TERM, child.id());
    let status = child.wait().unwrap();
    assert_eq!(status.signal(), Some(15), "ended by SIGTERM: {status}");
    assert!(entries().is_empty(), "left behind: {:?}", entries());
}

/// SIGTERM while `apprentice ARGS --out OUT` writes the regular file `OUT` (a `.json`),
/// five times: whatever the moment, no partial temporary file is left beside it, and
/// `OUT` holds the old file or a whole new one (`whole` checks the new one). The write
/// is caught in the act where possible: once the temporary file has content the process
/// is stopped (SIGSTOP), and if the file is still there, SIGTERM is sent with SIGCONT.
/// (The writer may still finish first: the file is then whole.)
#[cfg(unix)]
pub fn check_signal_during_file_write(args: &[&str], out: &Path, whole: impl Fn(&Value)) {
    let dir = out.parent().unwrap();
    let stem = out.file_stem().unwrap().to_str().unwrap();
    let args: Vec<&str> = args.iter().copied().chain(["--out", out.to_str().unwrap()]).collect();
    for _ in 0..5 {
        std::fs::write(out, "precious").unwrap();
        let mut child = spawn_quiet(&args, None);
        let tmp = dir.join(format!(".{stem}.tmp-{}.json", child.id()));
        let written = || std::fs::metadata(&tmp).is_ok_and(|m| m.len() > 0);
        while child.try_wait().unwrap().is_none() {
            if written() {
                kill(rustix::process::Signal::STOP, child.id());
                if written() {
                    kill(rustix::process::Signal::TERM, child.id());
                }
                kill(rustix::process::Signal::CONT, child.id());
                break;
            }
        }
        child.wait().unwrap();
        let names: Vec<String> =
            std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
        assert!(names.iter().all(|n| !n.contains(".tmp-")), "a temporary file is left: {names:?}");
        let text = std::fs::read_to_string(out).unwrap();
        if text != "precious" {
            whole(&serde_json::from_str(&text).expect("the new file is whole"));
        }
    }
}
