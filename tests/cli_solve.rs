//! `apprentice solve` and `apprentice gridworld`, run as a user would, against
//! answers computed independently of the crates under test.

mod common;

use common::{dense, lp_optimal_values, random_mdp, relative_error, run_ok, scratch, write};
use serde_json::Value;

/// Values must match the LP of Bellman's equations to this relative accuracy
/// (the issue asks 1e-8 of the values, 1e-6 to call it done).
const VALUE_TOLERANCE: f64 = 1e-8;

#[track_caller]
fn check_solve_against_lp(file: &Value, weights: Option<&[f64]>) {
    let dir = scratch();
    let mdp_path = write(dir.path(), "mdp.json", &file.to_string());
    let mut args = vec!["solve", "--mdp", &mdp_path, "--json"];
    let weights_path;
    let w: Vec<f64> = match weights {
        Some(w) => {
            weights_path = write(dir.path(), "w.json", &serde_json::to_string(w).unwrap());
            args.extend(["--weights", &weights_path]);
            w.to_vec()
        }
        None => file["reward_weights"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect(),
    };
    let stdout = run_ok(&args);
    let out: Value = serde_json::from_str(&stdout).expect("stdout is one json object");
    let keys: Vec<&str> = out.as_object().unwrap().keys().map(String::as_str).collect();
    assert_eq!(keys, ["objective", "policy", "values"]);
    let values: Vec<f64> = out["values"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    let policy: Vec<usize> = out["policy"].as_array().unwrap().iter().map(|x| x.as_u64().unwrap() as usize).collect();

    let mdp = dense(file, &w);
    let lp = lp_optimal_values(&mdp);
    let err = relative_error(&values, &lp);
    assert!(err <= VALUE_TOLERANCE, "values differ from the lp by {err:e} relative");

    // The policy is greedy: its action attains the maximum of Q* in every state.
    let scale = lp.iter().fold(1.0f64, |m, v| m.max(v.abs()));
    for (s, &a) in policy.iter().enumerate() {
        let q = |a: usize| mdp.r[s] + mdp.gamma * mdp.p[s][a].iter().zip(&lp).map(|(p, v)| p * v).sum::<f64>();
        let best = (0..mdp.p[s].len()).map(q).fold(f64::NEG_INFINITY, f64::max);
        assert!(best - q(a) <= 1e-8 * scale, "state {s}: action {a} is not greedy");
    }
    let objective: f64 = mdp.initial.iter().zip(&lp).map(|(d, v)| d * v).sum();
    assert!((out["objective"].as_f64().unwrap() - objective).abs() <= VALUE_TOLERANCE * scale);
}

#[test]
fn solve_matches_the_lp_on_random_mdps() {
    for seed in 0..12 {
        let n = 3 + (seed as usize * 7) % 40;
        let gamma = [0.5, 0.9, 0.99][seed as usize % 3];
        check_solve_against_lp(&random_mdp(seed, n, 1 + seed as usize % 4, 3, gamma), None);
    }
}

#[test]
fn solve_reads_weights_from_a_file() {
    let file = random_mdp(99, 20, 3, 2, 0.95);
    check_solve_against_lp(&file, Some(&[0.25, -1.0]));
}

#[test]
fn gridworld_files_solve_like_the_lp() {
    let dir = scratch();
    let path = dir.path().join("grid.json");
    let path = path.to_str().unwrap();
    run_ok(&["gridworld", "--size", "8", "--macrocell", "4", "--seed", "5", "--out", path]);
    let file: Value = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
    assert_eq!(file["states"], 64);
    assert_eq!(file["actions"], 4);
    assert_eq!(file["features"].as_array().unwrap().len(), 64);
    let w: Vec<f64> = file["reward_weights"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    assert_eq!(w.len(), 4);
    assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    check_solve_against_lp(&file, None);
}

#[test]
fn gridworld_is_deterministic_and_goes_to_stdout_without_out() {
    let a = run_ok(&["gridworld", "--size", "16", "--macrocell", "4", "--seed", "3"]);
    let b = run_ok(&["gridworld", "--size", "16", "--macrocell", "4", "--seed", "3"]);
    let c = run_ok(&["gridworld", "--size", "16", "--macrocell", "4", "--seed", "4"]);
    assert_eq!(a, b);
    assert_ne!(a, c);
    let file: Value = serde_json::from_str(&a).unwrap();
    assert_eq!(file["discount"].as_f64(), Some(0.99));
}

#[test]
fn readable_summary_without_json() {
    let dir = scratch();
    let path = write(dir.path(), "mdp.json", &random_mdp(1, 5, 2, 2, 0.9).to_string());
    let stdout = run_ok(&["solve", "--mdp", &path]);
    assert!(stdout.contains("objective"), "{stdout}");
}

#[test]
fn npz_made_by_numpy_solves_like_its_json_twin() {
    // tests/fixtures/small.npz and small.json were written by tests/fixtures/make_npz.py
    // with numpy from the same arrays.
    let fixtures = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures");
    let from_npz = run_ok(&["solve", "--mdp", &format!("{fixtures}/small.npz"), "--json"]);
    let from_json = run_ok(&["solve", "--mdp", &format!("{fixtures}/small.json"), "--json"]);
    let (a, b): (Value, Value) = (serde_json::from_str(&from_npz).unwrap(), serde_json::from_str(&from_json).unwrap());
    assert_eq!(a["policy"], b["policy"]);
    let va: Vec<f64> = a["values"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    let vb: Vec<f64> = b["values"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    assert!(relative_error(&va, &vb) < 1e-12);
    let fortran = run_ok(&["solve", "--mdp", &format!("{fixtures}/small_fortran.npz"), "--json"]);
    assert_eq!(serde_json::from_str::<Value>(&fortran).unwrap(), a, "fortran-ordered arrays read the same");
    let file: Value = serde_json::from_slice(&std::fs::read(format!("{fixtures}/small.json")).unwrap()).unwrap();
    check_solve_against_lp(&file, None);
}

/// Discounts close to 1, which the format allows (`[0, 1)`): on a gridworld, value
/// iteration's sweeps alone did not converge within their limit there ("did not
/// converge in 1000000 iterations" at 0.99999), and its exact Newton steps now take
/// over (solvers' `EXACT_STEPS_AFTER`).
#[test]
fn solve_is_optimal_with_discounts_close_to_one() {
    let dir = scratch();
    for (seed, gamma) in [(40, "0.99999"), (41, "0.9999999")] {
        let path = dir.path().join(format!("grid-{seed}.json"));
        let path = path.to_str().unwrap();
        run_ok(&[
            "gridworld",
            "--size",
            "8",
            "--macrocell",
            "4",
            "--seed",
            &seed.to_string(),
            "--discount",
            gamma,
            "--out",
            path,
        ]);
        let file: Value = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
        check_solve_is_optimal(&file);
        check_solve_is_optimal(&random_mdp(seed, 12, 3, 3, gamma.parse().unwrap()));
    }
}

/// The LP solver is not accurate enough close to `gamma = 1` (3.8e-4 relative at
/// 0.99999, where a dense policy iteration in numpy agreed with `solve` to 3e-12), so
/// the oracle here is Howard's optimality condition, checked by dense linear algebra:
/// the values are `V^pi` of the returned policy (a dense Gaussian elimination), and no
/// action improves on it, `Q^pi(s, a) <= V^pi(s)` (to rounding), so `pi` is optimal.
#[track_caller]
fn check_solve_is_optimal(file: &Value) {
    let dir = scratch();
    let mdp_path = write(dir.path(), "mdp.json", &file.to_string());
    let out: Value = serde_json::from_str(&run_ok(&["solve", "--mdp", &mdp_path, "--json"])).unwrap();
    let values = common::floats(&out["values"]);
    let policy = common::indices(&out["policy"]);
    let w = common::floats(&file["reward_weights"]);
    let mdp = dense(file, &w);
    let n = values.len();
    let a: Vec<Vec<f64>> = (0..n)
        .map(|s| (0..n).map(|t| f64::from(u8::from(s == t)) - mdp.gamma * mdp.p[s][policy[s]][t]).collect())
        .collect();
    let v_pi = common::dense_solve(a, mdp.r.clone());
    let err = relative_error(&values, &v_pi);
    assert!(err <= VALUE_TOLERANCE, "gamma {}: values differ from V^pi by {err:e} relative", mdp.gamma);
    let scale = v_pi.iter().fold(1.0f64, |m, v| m.max(v.abs()));
    for s in 0..n {
        for (action, row) in mdp.p[s].iter().enumerate() {
            let q = mdp.r[s] + mdp.gamma * row.iter().zip(&v_pi).map(|(p, v)| p * v).sum::<f64>();
            assert!(q - v_pi[s] <= 1e-10 * scale, "gamma {}: state {s}, action {action} improves on pi", mdp.gamma);
        }
    }
}
