//! `cargo xtask bench --vs-python`: the apprenticeship loop against a numpy/scipy
//! reference doing the same work on the same file (issue #7).
//!
//! 1. `cargo build --profile dist --bin apprentice` (the installed binary's profile, see
//!    the root `Cargo.toml`), then `apprentice gridworld --seed 1 --out
//!    target/bench/grid.json` (the paper's 128 x 128 gridworld).
//! 2. A virtual environment in `target/bench/venv` (`python3 -m venv`, then `pip install
//!    numpy scipy pymdptoolbox`); without `python3`, or if numpy and scipy do not
//!    install, the comparison is skipped with a message. pymdptoolbox is optional.
//! 3. The reference, written from [`REFERENCE`] to `target/bench/reference.py`: exact
//!    expert (value iteration for the file's weights, `mu_E` by a sparse LU), then 30
//!    projection iterations (Sec. 3.1), each one value iteration from zero values,
//!    stopped by pymdptoolbox's rule (span of the change below `0.01 (1 - gamma) /
//!    gamma`), and exact feature expectations by `scipy.sparse.linalg.splu`.
//! 4. Both run as whole processes (file loading included) on the same file, ours in
//!    three variants (the issue's command as it is, with `--planner-tolerance 1e-4`,
//!    the reference's planner guarantee, and the issue's command on one thread), and
//!    the reference, in three rounds (ours, ours, ours, reference), so that a change
//!    in the machine's load falls on both sides; each side's median is reported, each
//!    command must give the same distance in every round, and the one-thread run the
//!    same distance as the default; untimed, the default's and the one-thread run's
//!    `--json` reports must be the same bytes. Printed: each time, the ratios of the medians,
//!    the second core's gain, and
//!    the final distances `(1 - gamma) ||mu_E - mu_bar||_2` after 30 iterations (ours:
//!    the `(1 - gamma) t` of the summary that the command prints, `final t = ... ((1 -
//!    gamma) t = ...)`, seven digits; the command runs without `--json`, whose 1.1 MB
//!    of output would add its own time to the issue's command).

use std::path::Path;
use std::process::Command;
use std::time::Instant;

/// The numpy/scipy reference: plain, vectorised numpy and scipy's sparse LU.
pub const REFERENCE: &str = r#"
"""Reference for `cargo xtask bench --vs-python` (written by xtask/src/bench.rs).

Usage: python reference.py grid.json iterations
Prints one JSON line: seconds (inside the process), t_scaled = (1 - gamma) ||mu_E - mu_bar||
after the last iteration, total value-iteration sweeps, whether pymdptoolbox was found.
"""
import json
import sys
import time

start = time.perf_counter()
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

try:
    from mdptoolbox.util import getSpan as span
    HAVE_MDPTOOLBOX = True
except Exception:  # noqa: BLE001 - any import failure means "not available"
    HAVE_MDPTOOLBOX = False

    def span(x):
        return x.max() - x.min()

path, iterations = sys.argv[1], int(sys.argv[2])
with open(path) as f:
    data = json.load(f)
S, A, gamma = data["states"], data["actions"], data["discount"]
D = np.asarray(data["initial"], dtype=float)
tr = np.asarray(data["transitions"], dtype=float)
s, a, s2, p = tr[:, 0].astype(np.int64), tr[:, 1].astype(np.int64), tr[:, 2].astype(np.int64), tr[:, 3]
P = [sp.csr_matrix((p[a == k], (s[a == k], s2[a == k])), shape=(S, S)) for k in range(A)]
phi = np.asarray(data["features"], dtype=float)
w_true = np.asarray(data["reward_weights"], dtype=float)
sweeps = 0


def value_iteration(R):
    """pymdptoolbox's ValueIteration loop (Jacobi Bellman backups from V = 0) and its
    stopping rule: span(V_{n+1} - V_n) < epsilon (1 - gamma) / gamma, epsilon = 0.01."""
    global sweeps
    thresh = 0.01 * (1.0 - gamma) / gamma
    V = np.zeros(S)
    while True:
        Q = np.stack([R + gamma * (P[k] @ V) for k in range(A)])
        V_new = Q.max(axis=0)
        sweeps += 1
        done = span(V_new - V) < thresh
        V = V_new
        if done:
            return Q.argmax(axis=0)


def feature_expectations(policy):
    """mu = phi^T d with (I - gamma P_pi^T) d = D, by a sparse LU."""
    rows = [P[k][policy == k] for k in range(A)]
    order = np.concatenate([np.flatnonzero(policy == k) for k in range(A)])
    P_pi = sp.vstack(rows).tocsr()
    P_pi = P_pi[np.argsort(order)]
    M = (sp.identity(S, format="csc") - gamma * P_pi.T.tocsc()).tocsc()
    d = spla.splu(M).solve(D)
    return phi.T @ d


mu_e = feature_expectations(value_iteration(phi @ w_true))
rng = np.random.default_rng(0)
mu_bar = feature_expectations(rng.integers(0, A, size=S))
w = mu_e - mu_bar
for _ in range(iterations):
    unit = w / np.linalg.norm(w)
    mu = feature_expectations(value_iteration(phi @ unit))
    d = mu - mu_bar
    alpha = np.clip(d @ (mu_e - mu_bar) / (d @ d), 0.0, 1.0)
    mu_bar = mu_bar + alpha * d
    w = mu_e - mu_bar
t = np.linalg.norm(w)
print(json.dumps({"seconds": time.perf_counter() - start, "t_scaled": (1 - gamma) * t,
                  "sweeps": sweeps, "pymdptoolbox": HAVE_MDPTOOLBOX}))
"#;

/// Projection iterations of the comparison.
const ITERATIONS: usize = 30;

/// Rounds of (ours, ours, ours, reference); each side's median is reported.
const ROUNDS: usize = 3;

fn run(command: &mut Command, what: &str) -> Result<String, String> {
    let out = command.output().map_err(|e| format!("{what}: {e}"))?;
    if !out.status.success() {
        return Err(format!("{what} failed ({}): {}", out.status, String::from_utf8_lossy(&out.stderr).trim()));
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

fn median(mut x: Vec<f64>) -> f64 {
    x.sort_by(f64::total_cmp);
    x[x.len() / 2]
}

/// Runs the comparison from the workspace `root` and prints the table; skips (with a
/// message, returning `Ok`) when Python or its packages are not available.
pub fn vs_python(root: &Path) -> Result<(), String> {
    let python = match Command::new("python3").arg("--version").output() {
        Ok(out) if out.status.success() => "python3",
        _ => {
            println!("bench --vs-python: skipped, python3 is not installed");
            return Ok(());
        }
    };
    let bench = root.join("target").join("bench");
    std::fs::create_dir_all(&bench).map_err(|e| format!("{}: {e}", bench.display()))?;

    let cargo = crate::cargo();
    run(
        Command::new(cargo).args(["build", "--profile", "dist", "--bin", "apprentice"]).current_dir(root),
        "cargo build",
    )?;
    let apprentice = crate::dist_apprentice();
    let grid = bench.join("grid.json");
    run(Command::new(&apprentice).args(["gridworld", "--seed", "1", "--out"]).arg(&grid), "apprentice gridworld")?;

    let venv = bench.join("venv");
    let venv_python = venv.join("bin").join("python");
    if !venv_python.exists()
        && let Err(e) = run(Command::new(python).args(["-m", "venv"]).arg(&venv), "python3 -m venv")
    {
        println!("bench --vs-python: skipped, no virtual environment: {e}");
        return Ok(());
    }
    let pip = |packages: &[&str]| {
        run(Command::new(&venv_python).args(["-m", "pip", "install", "--quiet"]).args(packages), "pip install")
    };
    if let Err(e) = pip(&["numpy", "scipy"]) {
        println!("bench --vs-python: skipped, numpy and scipy did not install: {e}");
        return Ok(());
    }
    if let Err(e) = pip(&["pymdptoolbox"]) {
        println!("bench --vs-python: pymdptoolbox did not install ({e}); the reference uses numpy and scipy alone");
    }
    let script = bench.join("reference.py");
    std::fs::write(&script, REFERENCE).map_err(|e| format!("{}: {e}", script.display()))?;

    let iterations = ITERATIONS.to_string();
    // Ours twice: the issue's command as it is (planner certified to 1e-6 of
    // max|R| / (1 - gamma)), and with the reference's planner guarantee
    // (`--planner-tolerance 1e-4`: each policy within 0.01 max|R| of optimal, as
    // pymdptoolbox's rule with epsilon = 0.01 makes the reference's for max|R| <= 1).
    // And the issue's command on one thread (`RAYON_NUM_THREADS=1`): what the second
    // core gives, and a check that the thread count does not change the numbers.
    let variants: [(&str, &[&str], Option<&str>); 3] = [
        ("apprentice learn", &[], None),
        ("apprentice learn --planner-tolerance 1e-4", &["--planner-tolerance", "1e-4"], None),
        ("apprentice learn, one thread (RAYON_NUM_THREADS=1)", &[], Some("1")),
    ];
    let mut ours: Vec<(Vec<f64>, f64)> = vec![(Vec::new(), f64::NAN); variants.len()];
    // The issue's command, with `extra` arguments, on `threads` threads (`None`:
    // rayon's default, all cores, whatever the caller's environment says).
    let learn = |extra: &[&str], threads: Option<&str>| -> Command {
        let mut command = Command::new(&apprentice);
        match threads {
            Some(threads) => command.env("RAYON_NUM_THREADS", threads),
            None => command.env_remove("RAYON_NUM_THREADS"),
        };
        command
            .args(["learn", "--mdp"])
            .arg(&grid)
            .args(["--exact-expert", "--method", "projection", "--epsilon", "0"])
            .args(["--max-iterations", &iterations])
            .args(extra);
        command
    };
    let run_ours = |extra: &[&str], threads: Option<&str>| -> Result<(f64, f64), String> {
        let started = Instant::now();
        let out = run(&mut learn(extra, threads), "apprentice learn")?;
        let seconds = started.elapsed().as_secs_f64();
        let t_scaled = summary_t_scaled(&out).ok_or_else(|| format!("apprentice learn printed no final t: {out:?}"))?;
        Ok((seconds, t_scaled))
    };
    // Interleaved rounds (ours x 3, reference), so that a change in the load of the
    // shared machine falls on both sides.
    let mut reference_times = Vec::new();
    let mut reference: Option<serde_json::Value> = None;
    for _ in 0..ROUNDS {
        for (i, (_, extra, threads)) in variants.iter().enumerate() {
            let (seconds, t) = run_ours(extra, *threads)?;
            if !ours[i].0.is_empty() && ours[i].1.to_bits() != t.to_bits() {
                return Err(format!("apprentice learn is not deterministic: (1 - gamma) t {} against {t}", ours[i].1));
            }
            ours[i].0.push(seconds);
            ours[i].1 = t;
        }
        let started = Instant::now();
        let out = run(Command::new(&venv_python).arg(&script).arg(&grid).arg(&iterations), "reference.py")?;
        reference_times.push(started.elapsed().as_secs_f64());
        let this: serde_json::Value =
            serde_json::from_str(out.trim()).map_err(|e| format!("reference.py printed {out:?}: {e}"))?;
        if let Some(first) = &reference
            && (first["t_scaled"] != this["t_scaled"] || first["sweeps"] != this["sweeps"])
        {
            return Err(format!("reference.py is not deterministic: {first} against {this}"));
        }
        reference.get_or_insert(this);
    }
    let reference = reference.ok_or("reference.py did not run")?;
    let reference_t = reference["t_scaled"].as_f64().ok_or("reference.py: no t_scaled")?;
    let reference_seconds = median(reference_times.clone());
    let listed = |times: &[f64]| times.iter().map(|t| format!("{t:.3}")).collect::<Vec<_>>().join(", ");

    println!("128 x 128 gridworld (seed 1), exact expert, projection, {ITERATIONS} iterations, whole processes:");
    println!("| run | seconds | (1 - gamma) t after {ITERATIONS} iterations | ratio (reference / run) |");
    println!("|---|---:|---:|---:|");
    for ((name, _, _), (times, t)) in variants.iter().zip(&ours) {
        let seconds = median(times.clone());
        println!(
            "| {name} (median of {ROUNDS}: {}) | {seconds:.3} | {t:.4e} | {:.1}x |",
            listed(times),
            reference_seconds / seconds
        );
    }
    println!(
        "| numpy/scipy reference (pymdptoolbox rule{}, {} sweeps; median of {ROUNDS}: {}) | {reference_seconds:.3} | {reference_t:.4e} | 1.0x |",
        if reference["pymdptoolbox"].as_bool() == Some(true) { ", its getSpan" } else { ", no pymdptoolbox" },
        reference["sweeps"],
        listed(&reference_times)
    );
    let (two, one) = (&ours[0], &ours[2]);
    if two.1.to_bits() != one.1.to_bits() {
        return Err(format!(
            "apprentice learn depends on the thread count: (1 - gamma) t {} with the default threads against {} on one",
            two.1, one.1
        ));
    }
    // The summary has seven digits; the whole `--json` report (every t, w, mu and
    // policy, to the last bit that `{}` prints), untimed, must agree too.
    let report = |threads: Option<&str>| run(&mut learn(&["--json"], threads), "apprentice learn --json");
    let (two_json, one_json) = (report(None)?, report(Some("1"))?);
    if two_json != one_json {
        let at = two_json.bytes().zip(one_json.bytes()).position(|(a, b)| a != b).unwrap_or(two_json.len());
        let around = |text: &str| text.get(at.saturating_sub(60)..(at + 60).min(text.len())).unwrap_or("").to_owned();
        return Err(format!(
            "apprentice learn --json depends on the thread count: the reports differ from byte {at}: {:?} with the default threads, {:?} on one",
            around(&two_json),
            around(&one_json)
        ));
    }
    println!(
        "The default threads over one: {:.2}x (one thread's median over the default's); the same --json report, byte for byte ({} bytes), on both.",
        median(one.0.clone()) / median(two.0.clone()),
        two_json.len()
    );
    Ok(())
}

/// The `(1 - gamma) t` of `apprentice learn`'s summary line `final t = T ((1 - gamma) t
/// = S)`.
fn summary_t_scaled(out: &str) -> Option<f64> {
    let line = out.lines().find(|line| line.starts_with("final t = "))?;
    let (_, rest) = line.split_once("((1 - gamma) t = ")?;
    rest.strip_suffix(')')?.parse().ok()
}

#[cfg(test)]
mod tests {
    use super::summary_t_scaled;

    #[test]
    fn the_summary_gives_the_scaled_t() {
        let out = "projection: MaxIterations after 30 planner calls in 0.69 s\n\
                   final t = 7.029221e-1 ((1 - gamma) t = 7.029221e-3)\n\
                   mixture of 6 of 31 policies at distance 2.309555e-1 ((1 - gamma) distance = 2.309555e-3) from mu_E\n";
        assert_eq!(summary_t_scaled(out), Some(7.029221e-3));
        assert_eq!(summary_t_scaled("final t = 1e0\n"), None);
        assert_eq!(summary_t_scaled(""), None);
    }
}
