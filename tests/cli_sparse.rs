//! The sparse form of an MDP file's `features` (docs/formats.md, "Sparse features"):
//! `apprentice gridworld --sparse-features` writes it, every command gives the same
//! output for it as for the dense rows, and bad sparse input gets a one-line error
//! naming the state, exit code 2.

mod common;

use common::{check_input_error, random_mdp, run_ok, scratch, write};
use serde_json::{Value, json};

/// The same gridworld written in both forms, as (dense path, sparse path).
fn gridworld_files(dir: &std::path::Path, size: &str, macrocell: &str, seed: &str) -> (String, String) {
    let dense = dir.join("dense.json").to_str().unwrap().to_owned();
    let sparse = dir.join("sparse.json").to_str().unwrap().to_owned();
    let base = ["gridworld", "--size", size, "--macrocell", macrocell, "--seed", seed, "--out"];
    run_ok(&[&base[..], &[dense.as_str()]].concat());
    run_ok(&[&base[..], &[sparse.as_str(), "--sparse-features"]].concat());
    (dense, sparse)
}

fn read(path: &str) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// `solve --json` and `learn --json --exact-expert` print the same bytes for both files.
#[track_caller]
fn check_same_output(dense: &str, sparse: &str) {
    for command in [
        &["solve", "--json"][..],
        &["learn", "--json", "--exact-expert", "--max-iterations", "3"],
        &["learn", "--json", "--exact-expert", "--max-iterations", "3", "--method", "max-margin"],
    ] {
        let with = |path: &str| run_ok(&[&command[..1], &["--mdp", path], &command[1..]].concat());
        let (a, b) = (with(dense), with(sparse));
        assert!(!a.is_empty());
        assert_eq!(a, b, "apprentice {command:?} differs between the dense and the sparse file");
    }
}

#[test]
fn gridworld_files_in_both_forms_give_identical_output() {
    let dir = scratch();
    let (dense, sparse) = gridworld_files(dir.path(), "16", "4", "3");
    let (d, s) = (read(&dense), read(&sparse));
    for field in ["states", "actions", "discount", "initial", "transitions", "reward_weights"] {
        assert_eq!(d[field], s[field], "{field}");
    }
    // One pair [macrocell, 1] per state, and the dense rows are its one-hot vectors.
    assert_eq!(s["features"]["n_features"], 16);
    let rows = s["features"]["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 256);
    for (state, (row, dense_row)) in rows.iter().zip(d["features"].as_array().unwrap()).enumerate() {
        let (r, c) = (state / 16, state % 16);
        assert_eq!(row, &json!([[(r / 4) * 4 + c / 4, 1]]), "state {state}");
        let hot: Vec<usize> = dense_row
            .as_array()
            .unwrap()
            .iter()
            .enumerate()
            .filter(|(_, v)| v.as_f64() != Some(0.0))
            .map(|(i, _)| i)
            .collect();
        assert_eq!(hot, [(r / 4) * 4 + c / 4], "state {state}");
    }
    check_same_output(&dense, &sparse);
}

#[test]
fn general_sparse_features_give_identical_output() {
    // Random features with zeros, listed in reverse order with some explicit zeros.
    let mut file = random_mdp(5, 12, 3, 4, 0.9);
    let mut rows = Vec::new();
    for (s, row) in file["features"].as_array_mut().unwrap().iter_mut().enumerate() {
        let mut pairs = Vec::new();
        for (i, v) in row.as_array_mut().unwrap().iter_mut().enumerate().rev() {
            if (s + i) % 3 == 0 {
                *v = json!(0.0);
                if s % 2 == 0 {
                    pairs.push(json!([i, 0.0]));
                }
            } else {
                pairs.push(json!([i, v]));
            }
        }
        rows.push(Value::Array(pairs));
    }
    let dir = scratch();
    let dense = write(dir.path(), "dense.json", &file.to_string());
    file["features"] = json!({"n_features": 4, "rows": rows});
    let sparse = write(dir.path(), "sparse.json", &file.to_string());
    check_same_output(&dense, &sparse);
}

/// The valid file of tests/cli_errors.rs with its features in the sparse form.
fn valid() -> Value {
    let mut file = common::valid_mdp();
    file["features"] = json!({"n_features": 2, "rows": [[[0, 1]], [[1, 1]], []]});
    file
}

#[track_caller]
fn check_features(features: Value, needles: &[&str]) {
    let mut file = valid();
    file["features"] = features;
    let dir = scratch();
    let path = write(dir.path(), "bad.json", &file.to_string());
    check_input_error(&["solve", "--mdp", &path, "--json"], &[&["bad.json"][..], needles].concat());
}

#[test]
fn the_valid_sparse_file_is_valid_and_equals_the_dense_one() {
    let dir = scratch();
    let sparse = write(dir.path(), "sparse.json", &valid().to_string());
    let mut file = valid();
    file["features"] = json!([[1, 0], [0, 1], [0, 0]]);
    let dense = write(dir.path(), "dense.json", &file.to_string());
    check_same_output(&dense, &sparse);
    // Pairs in any order, listed zeros, indices written as 1.0.
    let mut file = valid();
    file["features"]["rows"] = json!([[[1, 0.0], [0, 1]], [[1.0, 1]], [[0, 0]]]);
    let other = write(dir.path(), "other.json", &file.to_string());
    check_same_output(&dense, &other);
}

#[test]
fn bad_sparse_features_are_named() {
    let rows = |rows: Value| json!({"n_features": 2, "rows": rows});
    check_features(
        rows(json!([[[0, 1]], [[2, 1]], []])),
        &["feature 2 of state 1 is out of range (there are 2 features)"],
    );
    check_features(rows(json!([[[0, 1]], [], [[1, 0.5], [1, 0.5]]])), &["feature 1 of state 2 is given twice"]);
    check_features(
        rows(json!([[[0, 1]], [[1, 1.5]], []])),
        &["feature 1 of state 1 is 1.5, expected a value in [0, 1]"],
    );
    check_features(rows(json!([[[0, -0.25]], [], []])), &["feature 0 of state 0 is -0.25, expected a value in [0, 1]"]);
    check_features(rows(json!([[[0, 1]], [[1, 1]]])), &["features has 2 rows, expected 3 (one per state)"]);
    check_features(rows(json!([[], [], [], []])), &["features has 4 rows, expected 3 (one per state)"]);
    check_features(rows(json!([[], [[0.5, 1]], []])), &["feature index 0.5 of state 1 is not a non-negative integer"]);
    check_features(rows(json!([[], [], [[-1, 1]]])), &["feature index -1 of state 2 is not a non-negative integer"]);
    check_features(
        rows(json!([[], [], [[1e20, 1]]])),
        &["feature 1e20 of state 2 is out of range (there are 2 features)"],
    );
    check_features(rows(json!([[[0, 1, 2]], [], []])), &["features.rows[0][0]"]);
    check_features(rows(json!([[], ["a"], []])), &["features.rows[1][0]"]);
    check_features(json!({"n_features": 2, "rows": [[], [], []], "extra": 1}), &["unknown field `extra`"]);
    check_features(json!({"rows": [[], [], []]}), &["missing field `n_features`"]);
    check_features(json!({"n_features": -1, "rows": [[], [], []]}), &["features.n_features"]);
    check_features(json!({"n_features": 0, "rows": [[], [], []]}), &["features.n_features is 0, expected at least 1"]);
    check_features(json!({"n_features": 3, "rows": [[], [], []]}), &["reward_weights has 2 values, expected 3"]);
    check_features(json!(5), &["features", "a list of feature rows or an object"]);
    // The dense form keeps its messages.
    check_features(json!([[1, 0], [0, 2], [0, 0]]), &["feature 1 of state 1 is 2"]);
    check_features(json!([[1, 0], [0], [0, 0]]), &["features of state 1 have 1 values, expected 2"]);
}

#[test]
fn a_huge_dense_gridworld_is_refused_before_it_is_built() {
    let dir = scratch();
    let out = dir.path().join("grid.json");
    let out = out.to_str().unwrap();
    let start = std::time::Instant::now();
    check_input_error(
        &["gridworld", "--size", "1024", "--out", out],
        &["1048576 states x 4096 features", "--sparse-features"],
    );
    assert!(start.elapsed().as_secs() < 5, "the refusal took {:?}", start.elapsed());
    assert!(!std::path::Path::new(out).exists(), "no file is written");
    // Bad flags are still reported before the size.
    check_input_error(&["gridworld", "--size", "1024", "--slip", "2", "--out", out], &["--slip 2 is invalid"]);
}

/// What cannot fit in this machine's memory at all is refused with a message, where
/// an allocation would abort the process (a black-box review's 200-byte file declaring
/// `n_features = 2^32 - 1` did; so did `gridworld --size 65535 --sparse-features`).
#[test]
fn work_larger_than_the_machine_is_refused_not_aborted() {
    // The check reads the machine's memory there; elsewhere it refuses nothing.
    let Some(total) = std::fs::read_to_string("/proc/meminfo").ok().and_then(|text| {
        let line = text.lines().find(|l| l.starts_with("MemTotal:"))?.to_owned();
        line.split_whitespace().nth(1)?.parse::<f64>().ok().map(|kib| kib * 1024.0)
    }) else {
        return;
    };
    let dir = scratch();
    let out = dir.path().join("grid.json");
    let out = out.to_str().unwrap();
    // 4.3e9 states: at least 2.5 TB.
    check_input_error(
        &["gridworld", "--size", "65535", "--sparse-features", "--out", out],
        &["--size 65535", "4294836225 states", "GB of memory this process may use"],
    );
    assert!(!std::path::Path::new(out).exists(), "no file is written");
    // mu_E, mu and w of 2^32 - 1 features: 103 GB (a machine with more would try).
    if total >= 24.0 * 4294967295.0 {
        return;
    }
    let mut file = common::valid_mdp();
    file["features"] = json!({"n_features": 4294967295u64, "rows": [[[0, 1.0]], [[1, 1.0]], []]});
    file.as_object_mut().unwrap().remove("reward_weights");
    let mdp = write(dir.path(), "wide.json", &file.to_string());
    let demos = write(dir.path(), "demos.json", r#"{"trajectories": [{"states": [0, 1, 2]}]}"#);
    check_input_error(
        &["learn", "--mdp", &mdp, "--demos", &demos],
        &["wide.json", "n_features = 4294967295", "GB of memory this process may use"],
    );
}

/// Work between the old lower bounds and what it really takes was tried and aborted on
/// an allocation under `ulimit -v` (a black-box review: `gridworld --size 2048
/// --sparse-features` in 3 GB, `sample` of 10^8 steps in 1 GB, LPAL and max-margin
/// with 10^7 features in 3 GB). Each is now refused up front; what fits still runs.
#[test]
fn work_larger_than_an_address_space_limit_is_refused_not_aborted() {
    let dir = scratch();
    let out = dir.path().join("out.json");
    let out = out.to_str().unwrap();
    let limit = 3_000_000;
    let refused = |kib: u64, args: &[&str], needles: &[&str]| {
        let run = common::run_limited(kib, args);
        common::check_refused(&run, &format!("{args:?} under ulimit -v {kib}"), needles);
        assert!(!std::path::Path::new(out).exists(), "{args:?}: no file is written");
    };
    refused(
        limit,
        &["gridworld", "--size", "2048", "--sparse-features", "--out", out],
        &["--size 2048", "needs at least 5.0 GB", "GB of memory this process may use"],
    );
    let mdp = write(dir.path(), "mdp.json", &random_mdp(3, 4, 2, 2, 0.9).to_string());
    refused(
        1_000_000,
        &["sample", "--mdp", &mdp, "--trajectories", "1", "--horizon", "100000000", "--out", out],
        &["--trajectories 1 x --horizon 100000000", "needs at least 1.8 GB"],
    );
    // Two states, 10^7 features (the file is small: the features are sparse).
    let wide = json!({
        "states": 2, "actions": 1, "discount": 0.9, "initial": [1, 0],
        "transitions": [[0, 0, 1, 1], [1, 0, 0, 1]],
        "features": {"n_features": 10_000_000, "rows": [[[0, 1.0]], []]},
    });
    let wide = write(dir.path(), "wide.json", &wide.to_string());
    let demos = write(dir.path(), "demos.json", r#"{"trajectories": [{"states": [0, 1]}]}"#);
    for (method, needle) in [
        ("lpal", "at least 450 bytes per feature for the linear program) needs at least 4.5 GB"),
        ("max-margin", "at least 900 bytes per feature for the cone program of Eq. 10-12) needs at least 9.0 GB"),
        ("mwal", "16 bytes per feature for each of its 100 rounds) needs at least 16.2 GB"),
    ] {
        let args = ["learn", "--mdp", &wide, "--demos", &demos, "--method", method];
        let run = common::run_limited(limit, &args);
        common::check_refused(&run, method, &["wide.json: learning with n_features = 10000000", needle]);
        assert!(run.stdout.is_empty());
    }
    // A gridworld without slip needs half as much (one successor per action instead of
    // four): 1024 x 1024 fits in 1 GB, and is written (a review found it refused).
    let run = common::run_limited(
        1_000_000,
        &["gridworld", "--size", "1024", "--slip", "0", "--sparse-features", "--out", out],
    );
    assert!(run.status.success(), "slip 0: {}", String::from_utf8_lossy(&run.stderr));
    std::fs::remove_file(out).unwrap();
    // The projection method holds three vectors of 10^7 numbers, and runs.
    let run = common::run_limited(limit, &["learn", "--mdp", &wide, "--demos", &demos, "--method", "projection"]);
    assert!(run.status.success(), "projection: {}", String::from_utf8_lossy(&run.stderr));
}
