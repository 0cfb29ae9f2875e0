//! `apprentice sample` and `apprentice learn` run as a user would; every number of the
//! JSON output is recomputed here independently (dense linear algebra, Eq. 4 and 5).

mod common;

use common::{
    check_input_error, dense_feature_expectations, distance, floats, indices, random_mdp, run_ok, scratch, write,
};
use serde_json::{Value, json};

/// Relative agreement asked of feature expectations recomputed here.
const MU_TOLERANCE: f64 = 1e-9;

struct Run {
    file: Value,
    out: Value,
}

fn learn(file: &Value, extra: &[&str]) -> Run {
    let dir = scratch();
    let path = write(dir.path(), "mdp.json", &file.to_string());
    let mut args = vec!["learn", "--mdp", &path, "--json"];
    args.extend(extra);
    let out: Value = serde_json::from_str(&run_ok(&args)).expect("one json object");
    Run { file: file.clone(), out }
}

#[track_caller]
fn check_output(run: &Run, method: &str, epsilon: f64) {
    let out = &run.out;
    let mut keys: Vec<&str> = out.as_object().unwrap().keys().map(String::as_str).collect();
    keys.sort_unstable();
    assert_eq!(
        keys,
        ["converged", "distance", "expert_feature_expectations", "iterations", "method", "mixture", "policies"]
    );
    assert_eq!(out["method"], method);
    let k = run.file["features"][0].as_array().unwrap().len();
    let n = run.file["states"].as_u64().unwrap() as usize;
    let mu_e = floats(&out["expert_feature_expectations"]);
    assert_eq!(mu_e.len(), k);
    let iterations = out["iterations"].as_array().unwrap();
    let policies = out["policies"].as_array().unwrap();
    assert_eq!(iterations.len(), policies.len(), "one iteration entry per policy");
    let scale = mu_e.iter().fold(1.0f64, |m, x| m.max(x.abs()));
    let mut mus = Vec::new();
    for (i, (it, policy)) in iterations.iter().zip(policies).enumerate() {
        let mut it_keys: Vec<&str> = it.as_object().unwrap().keys().map(String::as_str).collect();
        it_keys.sort_unstable();
        assert_eq!(it_keys, ["mu", "t", "w"]);
        assert_eq!(floats(&it["w"]).len(), k);
        let policy = indices(policy);
        assert_eq!(policy.len(), n);
        let mu = floats(&it["mu"]);
        let oracle = dense_feature_expectations(&run.file, &policy);
        assert!(distance(&mu, &oracle) <= MU_TOLERANCE * scale, "mu of policy {i} differs from the dense oracle");
        if i > 0 {
            let (t, t_before) = (it["t"].as_f64().unwrap(), iterations[i - 1]["t"].as_f64().unwrap());
            assert!(t <= t_before * (1.0 + 1e-9), "t increased at {i}: {t_before} -> {t}");
        }
        mus.push(mu);
    }
    // Entry 0: the random pi^(0), at distance ||mu_E - mu^(0)||.
    assert!((iterations[0]["t"].as_f64().unwrap() - distance(&mu_e, &mus[0])).abs() <= 1e-9 * scale);
    // The mixture: weights on the simplex, aligned with policies, reproducing its point.
    let lambda = floats(&out["mixture"]["weights"]);
    assert_eq!(lambda.len(), policies.len());
    assert!(lambda.iter().all(|&l| l >= 0.0));
    assert!((lambda.iter().sum::<f64>() - 1.0).abs() < 1e-9);
    assert!(lambda.iter().filter(|&&l| l > 0.0).count() <= k + 1, "Caratheodory: at most k + 1 policies");
    let point: Vec<f64> = (0..k).map(|j| lambda.iter().zip(&mus).map(|(l, m)| l * m[j]).sum()).collect();
    let reported = floats(&out["mixture"]["feature_expectations"]);
    assert!(distance(&point, &reported) <= MU_TOLERANCE * scale);
    let d = out["distance"].as_f64().unwrap();
    assert!((d - distance(&mu_e, &point)).abs() <= MU_TOLERANCE * scale);
    // The closest point of the hull is at least as close as the method's own point.
    let last_t = iterations.last().unwrap()["t"].as_f64().unwrap();
    assert!(d <= last_t * (1.0 + 1e-6) + 1e-9 * scale, "mixture distance {d} above the last t {last_t}");
    if out["converged"].as_bool().unwrap() {
        assert!(last_t <= epsilon);
        assert!(d <= epsilon * (1.0 + 1e-6));
    }
}

#[test]
fn both_methods_on_random_mdps_with_an_exact_expert() {
    for seed in 0..4 {
        let file = random_mdp(seed, 25, 3, 3, 0.9);
        for method in ["projection", "max-margin"] {
            let run =
                learn(&file, &["--exact-expert", "--method", method, "--epsilon", "0.01", "--max-iterations", "60"]);
            check_output(&run, method, 0.01);
            // The exact expert: mu of the optimal policy from `solve`.
            let dir = scratch();
            let path = write(dir.path(), "mdp.json", &file.to_string());
            let solved: Value = serde_json::from_str(&run_ok(&["solve", "--mdp", &path, "--json"])).unwrap();
            let mu_star = dense_feature_expectations(&file, &indices(&solved["policy"]));
            assert!(distance(&floats(&run.out["expert_feature_expectations"]), &mu_star) < 1e-9 * 10.0);
        }
    }
    // A looser planner is still checked field by field, and reaches the same epsilon.
    let file = random_mdp(7, 25, 3, 3, 0.9);
    let args = ["--exact-expert", "--epsilon", "0.01", "--max-iterations", "60", "--planner-tolerance", "1e-4"];
    check_output(&learn(&file, &args), "projection", 0.01);
}

#[test]
fn gridworld_with_sampled_demonstrations() {
    let dir = scratch();
    let grid = dir.path().join("grid.json");
    let demos = dir.path().join("demos.json");
    let (grid, demos) = (grid.to_str().unwrap(), demos.to_str().unwrap());
    run_ok(&["gridworld", "--size", "8", "--macrocell", "4", "--seed", "2", "--out", grid]);
    run_ok(&["sample", "--mdp", grid, "--trajectories", "20", "--horizon", "50", "--seed", "9", "--out", demos]);
    let file: Value = serde_json::from_slice(&std::fs::read(grid).unwrap()).unwrap();
    let demos_json: Value = serde_json::from_slice(&std::fs::read(demos).unwrap()).unwrap();
    let trajectories = demos_json["trajectories"].as_array().unwrap();
    assert_eq!(trajectories.len(), 20);
    // The demonstrator is the optimal policy: every action is the one `solve` gives.
    let solved: Value = serde_json::from_str(&run_ok(&["solve", "--mdp", grid, "--json"])).unwrap();
    let optimal = indices(&solved["policy"]);
    for t in trajectories {
        let (states, actions) = (indices(&t["states"]), indices(&t["actions"]));
        assert_eq!((states.len(), actions.len()), (50, 50));
        assert!(states.iter().zip(&actions).all(|(&s, &a)| optimal[s] == a));
    }
    for method in ["projection", "max-margin"] {
        let out: Value = serde_json::from_str(&run_ok(&[
            "learn",
            "--mdp",
            grid,
            "--demos",
            demos,
            "--method",
            method,
            "--max-iterations",
            "15",
            "--json",
        ]))
        .unwrap();
        let run = Run { file: file.clone(), out };
        check_output(&run, method, 0.1);
        // Eq. 5, recomputed from the file: (1/m) sum_i sum_t gamma^t phi(s_t).
        let gamma = file["discount"].as_f64().unwrap();
        let phi = file["features"].as_array().unwrap();
        let mut mu_hat = vec![0.0; 4];
        for t in trajectories {
            for (step, s) in indices(&t["states"]).into_iter().enumerate() {
                for (j, m) in mu_hat.iter_mut().enumerate() {
                    *m += gamma.powi(step as i32) * phi[s][j].as_f64().unwrap() / 20.0;
                }
            }
        }
        assert!(distance(&floats(&run.out["expert_feature_expectations"]), &mu_hat) < 1e-9);
    }
}

#[test]
fn sampling_is_seeded() {
    let dir = scratch();
    let path = write(dir.path(), "mdp.json", &random_mdp(5, 10, 2, 2, 0.9).to_string());
    let read = |seed: &str, name: &str| {
        let out = dir.path().join(name);
        run_ok(&["sample", "--mdp", &path, "--trajectories", "5", "--seed", seed, "--out", out.to_str().unwrap()]);
        std::fs::read(out).unwrap()
    };
    assert_eq!(read("1", "a.json"), read("1", "b.json"));
    assert_ne!(read("1", "a.json"), read("2", "c.json"));
}

#[test]
fn epsilon_zero_runs_every_iteration() {
    let run = learn(&random_mdp(8, 12, 2, 2, 0.9), &["--exact-expert", "--epsilon", "0", "--max-iterations", "5"]);
    let n = run.out["iterations"].as_array().unwrap().len();
    // 1 + 5 policies, unless the planner found nothing better before (NoImprovement).
    assert!(n <= 6);
    check_output(&run, "projection", 0.0);
}

#[test]
fn readable_progress_without_json() {
    let dir = scratch();
    let path = write(dir.path(), "mdp.json", &random_mdp(3, 10, 2, 2, 0.9).to_string());
    let out = common::run(&["learn", "--mdp", &path, "--exact-expert", "--max-iterations", "3", "--epsilon", "0"]);
    assert!(out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.lines().filter(|l| l.starts_with("policy")).count() >= 2, "{stderr}");
    assert!(stderr.contains("elapsed"));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("distance"));
    // How the run ended, in words (it printed `MaxIterations`, the enum's name, before).
    let first = stdout.lines().next().unwrap();
    let calls = stderr.lines().filter(|l| l.starts_with("policy")).count() - 1;
    let ends = [
        format!("projection: stopped after {calls} planner calls (--max-iterations) ("),
        format!("projection: stopped after {calls} planner calls, no new policy improving along w ("),
    ];
    assert!(ends.iter().any(|e| first.starts_with(e.as_str())), "{first}");
}

#[test]
fn bad_demonstrations_and_flags() {
    let dir = scratch();
    let file = random_mdp(1, 6, 2, 2, 0.9);
    let mdp = write(dir.path(), "mdp.json", &file.to_string());
    let check = |demos: Value, needles: &[&str]| {
        let path = write(dir.path(), "demos.json", &demos.to_string());
        check_input_error(&["learn", "--mdp", &mdp, "--demos", &path], needles);
    };
    check(
        json!({"trajectories": [{"states": [0, 6]}]}),
        &["trajectory 0, step 1: state 6 is out of range (there are 6 states)"],
    );
    check(
        json!({"trajectories": [{"states": [0, 1], "actions": [0, 2]}]}),
        &["trajectory 0, step 1: action 2 is out of range"],
    );
    check(json!({"trajectories": [{"states": [0, 1], "actions": [0]}]}), &["trajectory 0 has 1 actions for 2 states"]);
    check(json!({"trajectories": []}), &["no trajectory"]);
    check(json!({"trajectories": [{"states": [1]}, {"states": []}]}), &["trajectory 1 is empty"]);
    check(
        json!({"trajectories": [{"states": [1, 2], "features": [[0, 1], [0, 1, 1]]}]}),
        &["trajectory 0, step 1: features has 3 values, expected 2"],
    );
    check(
        json!({"trajectories": [{"states": [1, 2], "features": [[0, 1]]}]}),
        &["trajectory 0 has 1 feature vectors for 2 states"],
    );
    check(
        json!({"trajectories": [{"states": [1], "features": [["a", "b"]]}]}),
        &["trajectory 0, step 0: features is not a list of numbers"],
    );
    check(json!({"trajectories": [{"states": [1], "features": 3}]}), &["trajectory 0: features is not a list"]);
    // A repeated field is refused, the recorded ones as the named ones (json! cannot
    // write one twice).
    let twice = r#"{"trajectories": [{"states": [0], "features": "junk", "features": [[1, 0]]}]}"#;
    let path = write(dir.path(), "twice.json", twice);
    check_input_error(
        &["learn", "--mdp", &mdp, "--demos", &path],
        &["twice.json", "trajectories[0]", "duplicate field `features`"],
    );
    check(
        json!({"trajectories": [{"states": [-1]}]}),
        &["trajectories[0].states[0]", "expected a non-negative integer"],
    );
    check(json!({"trajectories": [{"states": [0, 1], "actions": [0, 0.5]}]}), &["trajectories[0].actions[1]", "0.5"]);
    // Integral floats are integers: the same demonstrations written `2.0` learn the same.
    let learned = |demos: Value| {
        let path = write(dir.path(), "demos.json", &demos.to_string());
        common::run_ok(&["learn", "--mdp", &mdp, "--demos", &path, "--max-iterations", "3", "--json"])
    };
    assert_eq!(
        learned(json!({"trajectories": [{"states": [0, 1, 2.0], "actions": [0, 1.0, 0]}]})),
        learned(json!({"trajectories": [{"states": [0, 1, 2], "actions": [0, 1, 0]}]}))
    );
    // `null` optional fields (Python's None) are absent, as before the readers above.
    assert_eq!(
        learned(json!({"trajectories": [{"states": [0, 1, 2], "actions": null, "features": null}]})),
        learned(json!({"trajectories": [{"states": [0, 1, 2]}]}))
    );
    check(json!({"trajectory": []}), &["unknown field", "trajectory"]);
    check(json!([[{"states": [0, 1]}]]), &["expected a json object with named fields", "found an array"]);
    check(json!({"trajectories": [[[0, 1]]]}), &["trajectories[0]", "expected a trajectory object"]);
    let empty = write(dir.path(), "empty.json", "");
    check_input_error(&["learn", "--mdp", &mdp, "--demos", &empty], &["empty.json", "empty"]);
    check_input_error(&["learn", "--mdp", &mdp], &["--demos", "--exact-expert"]);
    check_input_error(&["learn", "--mdp", &mdp, "--exact-expert", "--demos", &empty], &["cannot be used with"]);
    check_input_error(&["learn", "--mdp", &mdp, "--exact-expert", "--epsilon", "-1"], &["--epsilon -1"]);
    // A negative exponent (`-1e-6`) reaches our check, not clap's flag parser.
    check_input_error(
        &["learn", "--mdp", &mdp, "--exact-expert", "--epsilon", "-1e-6"],
        &["--epsilon -1e-6 is invalid"],
    );
    check_input_error(&["learn", "--mdp", &mdp, "--exact-expert", "--epsilon", "--json"], &["'--json'", "--epsilon"]);
    for bad in ["0", "-0.001", "-1e-6", "nan", "inf"] {
        check_input_error(
            &["learn", "--mdp", &mdp, "--exact-expert", "--planner-tolerance", bad],
            &["--planner-tolerance"],
        );
    }
    check_input_error(&["learn", "--mdp", &mdp, "--exact-expert", "--method", "svm"], &["invalid value 'svm'"]);
    // A negative count is the flag's invalid value, not an unknown flag '-3'.
    check_input_error(
        &["learn", "--mdp", &mdp, "--exact-expert", "--max-iterations", "-3"],
        &["invalid value '-3'", "--max-iterations"],
    );
    check_input_error(
        &["learn", "--mdp", &mdp, "--exact-expert", "--method", "mwal", "--epsilon", "0.1", "--max-iterations", "0"],
        &["--max-iterations 0 is invalid for mwal: its number of rounds T must be from 1 to 1000000"],
    );
    check_input_error(
        &["learn", "--mdp", &mdp, "--exact-expert", "--method", "mwal", "--max-iterations", "1000001"],
        &["--max-iterations 1000001 is invalid for mwal"],
    );
    // The help gives the same range as the refusal.
    assert!(run_ok(&["learn", "--help"]).contains("T, from 1 to 1000000"));
    let mut no_weights = file.clone();
    no_weights.as_object_mut().unwrap().remove("reward_weights");
    let path = write(dir.path(), "nw.json", &no_weights.to_string());
    check_input_error(&["learn", "--mdp", &path, "--exact-expert"], &["no reward_weights", "--demos"]);
    let output = common::run(&["learn", "--mdp", &path, "--exact-expert"]);
    assert!(!String::from_utf8_lossy(&output.stderr).contains("--weights"), "learn has no --weights flag");
    check_input_error(&["sample", "--mdp", &mdp, "--trajectories", "0", "--out", "x.json"], &["--trajectories"]);
    // An output that cannot be written is found before the plan is made.
    check_input_error(
        &["sample", "--mdp", &mdp, "--trajectories", "1", "--out", "/nonexistent/x.json"],
        &["directory /nonexistent does not exist"],
    );
    // Sizes that do not fit: an error before any work, not a panic or an abort.
    let huge = usize::MAX.to_string();
    for (m, h) in [("1", huge.as_str()), (huge.as_str(), "1"), ("1000000000", "1"), ("10001", "10000")] {
        check_input_error(
            &["sample", "--mdp", &mdp, "--trajectories", m, "--horizon", h, "--out", "x.json"],
            &["more than the 100000000 steps"],
        );
    }
    check_input_error(
        &["sample", "--mdp", &mdp, "--trajectories", "100000000", "--out", "x.json"],
        &["(the default for this discount)"],
    );
}

#[test]
fn the_methods_beyond_the_paper_fill_the_same_json() {
    let file = random_mdp(21, 15, 3, 3, 0.9);
    for (method, extra) in [
        ("lpal", vec![]),
        ("mwal", vec!["--max-iterations", "40", "--epsilon", "0.1"]),
        ("maxent", vec!["--max-iterations", "200", "--epsilon", "1e-4"]),
    ] {
        let mut args = vec!["--exact-expert", "--method", method];
        args.extend(extra);
        let run = learn(&file, &args);
        let out = &run.out;
        assert_eq!(out["method"], method);
        let mu_e = floats(&out["expert_feature_expectations"]);
        let policies = out["policies"].as_array().unwrap();
        let lambda = floats(&out["mixture"]["weights"]);
        assert_eq!(lambda.len(), policies.len());
        assert!((lambda.iter().sum::<f64>() - 1.0).abs() < 1e-9 && lambda.iter().all(|&l| l >= 0.0));
        // The mixture's feature expectations, recomputed from the printed policies.
        let mut point = vec![0.0; 3];
        for (policy, l) in policies.iter().zip(&lambda) {
            let rows: Vec<Vec<f64>> = match policy.as_array().unwrap().first() {
                Some(Value::Array(_)) => policy.as_array().unwrap().iter().map(floats).collect(),
                _ => {
                    indices(policy).into_iter().map(|a| (0..3).map(|b| f64::from(u8::from(a == b))).collect()).collect()
                }
            };
            rows.iter().for_each(|r| assert!((r.iter().sum::<f64>() - 1.0).abs() < 1e-9));
            let mu = common::dense_feature_expectations_stochastic(&file, &rows);
            point.iter_mut().zip(&mu).for_each(|(p, m)| *p += l * m);
        }
        let reported = floats(&out["mixture"]["feature_expectations"]);
        assert!(distance(&point, &reported) < 1e-7, "{method}: {point:?} vs {reported:?}");
        assert!((out["distance"].as_f64().unwrap() - distance(&mu_e, &point)).abs() < 1e-7);
        assert!(!out["iterations"].as_array().unwrap().is_empty());
        // The expert is attainable: LPAL and MaxEnt match it closely.
        if method != "mwal" {
            assert!(out["converged"].as_bool().unwrap(), "{method} did not converge");
            assert!(distance(&mu_e, &point) < 0.05, "{method}: distance {}", distance(&mu_e, &point));
        }
    }
}

/// LPAL and MWAL assume `w*` in the simplex; `--complement-features` runs them on
/// `[phi, 1 - phi]` (irl's `with_complements`), which covers signed weights: a margin
/// `m` over the `2k` features gives `(1 - gamma) w . (mu - mu_E) >= ||w||_1 m` for every
/// signed `w` (irl::beyond's documentation). Checked against the expert's value from
/// the LP of Bellman's equations, with every policy's `mu` recomputed densely.
#[test]
fn complement_features_cover_signed_weights() {
    let file = random_mdp(31, 12, 3, 3, 0.9);
    let (k, gamma) = (3, 0.9);
    let w = floats(&file["reward_weights"]);
    assert!(w.iter().any(|x| *x < 0.0), "the test needs a signed w*");
    let expert: f64 = {
        let mdp = common::dense(&file, &w);
        common::lp_optimal_values(&mdp).iter().zip(&mdp.initial).map(|(v, d)| v * d).sum()
    };
    let l1: f64 = w.iter().map(|x| x.abs()).sum();
    // The width of a converged run's certified bracket on the game value: LPAL's 1e-6,
    // MWAL's (1 - gamma) epsilon.
    for (method, epsilon, width) in [("lpal", "0.1", 1e-6), ("mwal", "0.5", (1.0 - gamma) * 0.5)] {
        let run = learn(
            &file,
            &[
                "--exact-expert",
                "--method",
                method,
                "--complement-features",
                "--epsilon",
                epsilon,
                "--max-iterations",
                "400",
            ],
        );
        let out = &run.out;
        assert!(out["converged"].as_bool().unwrap(), "{method} did not converge");
        let mu_e = floats(&out["expert_feature_expectations"]);
        let point = floats(&out["mixture"]["feature_expectations"]);
        assert_eq!((mu_e.len(), point.len()), (2 * k, 2 * k));
        // The complements' expectations: every visitation sums to 1 / (1 - gamma).
        for i in 0..k {
            assert!((mu_e[k + i] - (1.0 / (1.0 - gamma) - mu_e[i])).abs() < 1e-9);
            assert!((point[k + i] - (1.0 / (1.0 - gamma) - point[i])).abs() < 1e-9);
        }
        // The mixture's value for the signed w*, from the printed policies.
        let lambda = floats(&out["mixture"]["weights"]);
        let mut value = 0.0;
        for (policy, l) in out["policies"].as_array().unwrap().iter().zip(&lambda) {
            let rows: Vec<Vec<f64>> = match policy.as_array().unwrap().first() {
                Some(Value::Array(_)) => policy.as_array().unwrap().iter().map(floats).collect(),
                _ => {
                    indices(policy).into_iter().map(|a| (0..3).map(|b| f64::from(u8::from(a == b))).collect()).collect()
                }
            };
            let mu = common::dense_feature_expectations_stochastic(&file, &rows);
            value += l * w.iter().zip(&mu).map(|(a, b)| a * b).sum::<f64>();
        }
        // Converged: the margin is within `width` of the game's value, 0 here (mu_E is
        // attainable), so it is at least `-width`.
        let slack = l1 * width;
        let gap = (1.0 - gamma) * (value - expert);
        assert!(gap >= -slack - 1e-9, "{method}: (1 - gamma) (value - expert) = {gap}, allowed -{slack}");
    }
    // docs/formats.md's example (tests/fixtures/signed_weight.json: one feature,
    // w* = -1): without the flag LPAL maximises the feature and reports convergence.
    let fixture: Value = serde_json::from_str(include_str!("fixtures/signed_weight.json")).unwrap();
    let value_of = |args: &[&str]| {
        let out = learn(&fixture, args).out;
        let rows: Vec<Vec<f64>> = out["policies"][0].as_array().unwrap().iter().map(floats).collect();
        (-common::dense_feature_expectations_stochastic(&fixture, &rows)[0], out["converged"].as_bool().unwrap())
    };
    let expert: f64 = {
        let mdp = common::dense(&fixture, &[-1.0]);
        common::lp_optimal_values(&mdp).iter().zip(&mdp.initial).map(|(v, d)| v * d).sum()
    };
    assert!((expert - -0.9545).abs() < 1e-4, "{expert}");
    let (plain, converged) = value_of(&["--exact-expert", "--method", "lpal"]);
    assert!(converged && (plain - -8.084).abs() < 1e-3, "{plain}");
    let (complemented, _) = value_of(&["--exact-expert", "--method", "lpal", "--complement-features"]);
    assert!((complemented - expert).abs() < 1e-6, "{complemented} against {expert}");
    // The paper's methods take signed weights as they are.
    let dir = scratch();
    let mdp = write(dir.path(), "mdp.json", &file.to_string());
    check_input_error(
        &["learn", "--mdp", &mdp, "--exact-expert", "--complement-features"],
        &["--complement-features is for --method lpal and mwal"],
    );
}
