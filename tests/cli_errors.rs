//! Every bad input gets a one-line error naming the problem and where, exit code 2,
//! no panic and no output file (foundation issue, "Bad input").

mod common;

use common::{check_input_error, random_mdp, scratch, write};
use serde_json::{Value, json};

/// A valid 3-state, 2-action file to break one field at a time.
fn valid() -> Value {
    common::valid_mdp()
}

#[track_caller]
fn check_mdp_text(text: &str, needles: &[&str]) {
    let dir = scratch();
    let path = write(dir.path(), "bad.json", text);
    check_input_error(&["solve", "--mdp", &path, "--json"], needles);
}

#[track_caller]
fn check_mdp(file: Value, needles: &[&str]) {
    check_mdp_text(&file.to_string(), needles);
}

fn with(field: &str, value: Value) -> Value {
    let mut file = valid();
    file[field] = value;
    file
}

#[test]
fn the_valid_file_is_valid() {
    let dir = scratch();
    let path = write(dir.path(), "ok.json", &valid().to_string());
    let out = common::run_ok(&["solve", "--mdp", &path, "--json"]);
    // Counts written as integral floats are integers too (JSON Schema's `integer`, the
    // schema of docs/formats.md): the same file with `3.0` and `2.0` solves the same.
    let mut floats = valid();
    floats["states"] = json!(3.0);
    floats["actions"] = json!(2.0);
    let path = write(dir.path(), "floats.json", &floats.to_string());
    assert_eq!(common::run_ok(&["solve", "--mdp", &path, "--json"]), out);
}

#[test]
fn unreadable_files() {
    check_mdp_text("", &["bad.json", "empty"]);
    check_mdp_text("{\"states\": 3, \"actions\": 2, \"disc", &["bad.json", "truncated"]);
    check_mdp_text("{states: 3}", &["bad.json", "invalid json", "line 1"]);
    check_mdp_text("[1, 2, 3]", &["bad.json", "expected a json object with named fields", "found an array"]);
    // The fields in order, without their names, are not the format either (serde would
    // read them as the struct), and no internal type name reaches the user.
    let positional = r#"[3, 2, 0.9, [1, 0, 0], [[0, 0, 1, 0.7], [0, 0, 0, 0.3], [0, 1, 1, 1], [1, 0, 2, 1],
        [1, 1, 0, 1], [2, 0, 2, 1], [2, 1, 2, 1]], [[1, 0], [0, 1], [0, 0]], [0.5, -0.5]]"#;
    check_mdp_text(positional, &["bad.json", "found an array"]);
    check_mdp_text("\"mdp\"", &["bad.json", "expected an mdp object"]);
    check_mdp_text("\u{0}\u{1}\u{2}binary", &["bad.json"]);
    // A byte order mark (some editors add one) is named, not "expected value".
    check_mdp_text(&format!("\u{feff}{}", valid()), &["bad.json", "byte order mark"]);
    // UTF-16 with its mark, as Windows PowerShell's `>` writes it.
    let dir = scratch();
    let utf16: Vec<u8> =
        [0xFF, 0xFE].into_iter().chain(valid().to_string().encode_utf16().flat_map(|u| u.to_le_bytes())).collect();
    let path = dir.path().join("utf16.json");
    std::fs::write(&path, utf16).unwrap();
    check_input_error(
        &["solve", "--mdp", path.to_str().unwrap()],
        &["utf16.json", "is UTF-16 text", "save it as UTF-8"],
    );
    let truncated = valid().to_string();
    check_mdp_text(&truncated[..truncated.len() / 2], &["truncated"]);
    check_input_error(&["solve", "--mdp", "/nonexistent/mdp.json"], &["/nonexistent/mdp.json", "No such file"]);
    let mut file = valid();
    file.as_object_mut().unwrap().remove("discount");
    check_mdp(file, &["missing field `discount`"]);
    check_mdp(with("transitionz", json!([])), &["unknown field `transitionz`"]);
    // A field name with a newline is echoed escaped, on one line.
    check_mdp(with("bad\nname", json!(1)), &["unknown field `bad\\nname`"]);
}

#[test]
fn bad_probabilities() {
    check_mdp_text(&valid().to_string().replace("0.7", "NaN"), &["invalid json"]);
    let mut file = valid();
    file["transitions"][0] = json!([0, 0, 1, -0.7]);
    check_mdp(file, &["transition row 0", "probability -0.7 is not in [0, 1]"]);
    let mut file = valid();
    file["transitions"][3] = json!([1, 0, 1, 1.3]);
    check_mdp(file, &["transition row 3", "probability 1.3"]);
    let mut file = valid();
    file["transitions"][6] = json!([2, 1, 1, 0.8]);
    check_mdp(file, &["transition row (state 2, action 1) sums to 1.3"]);
    let mut file = valid();
    file["transitions"].as_array_mut().unwrap().remove(4);
    check_mdp(file, &["transition row (state 1, action 1) is missing"]);
}

#[test]
fn bad_indices() {
    let mut file = valid();
    file["transitions"][2] = json!([0, 1, 3, 1.0]);
    check_mdp(file, &["transition row 2", "next state 3 is out of range (there are 3)"]);
    let mut file = valid();
    file["transitions"][1] = json!([0, 0, 1, 0.3, 1]);
    check_mdp(
        file,
        &["transitions[1]: invalid length 5, expected a transition row [state, action, next_state, probability]"],
    );
    let mut file = valid();
    file["transitions"][1] = json!([0, 0, 1]);
    check_mdp(file, &["transitions[1]: invalid length 3"]);
    let mut file = valid();
    file["transitions"][2] = json!([0, 2, 2, 1.0]);
    check_mdp(file, &["transition row 2", "action 2 is out of range"]);
    let mut file = valid();
    file["transitions"][2] = json!([0, -1, 2, 1.0]);
    check_mdp(file, &["transition row 2", "action -1 is not a non-negative integer"]);
    let mut file = valid();
    file["transitions"][2] = json!([0.5, 1, 2, 1.0]);
    check_mdp(file, &["transition row 2", "state 0.5 is not a non-negative integer"]);
    // Integers too large for any MDP are out of range, and shown in exponent form (the
    // message once printed all 301 digits of 1e300 and called it "not an integer").
    let mut file = valid();
    file["transitions"][2] = json!([0, 0, 1e300, 1.0]);
    check_mdp(file, &["transition row 2: next state 1e300 is out of range (there are 3)"]);
    let mut file = valid();
    file["transitions"][2] = json!([0, 4294967296u64, 2, 1.0]);
    check_mdp(file, &["transition row 2: action 4294967296 is out of range (there are 2)"]);
    let mut file = valid();
    file["transitions"][2] = json!([0, 0, 1e-300, 1.0]);
    check_mdp(file, &["transition row 2: next state 1e-300 is not a non-negative integer"]);
    // A count past the index type is named as such before any index is.
    let mut file = with("states", json!(5_000_000_000u64));
    file["transitions"][2] = json!([0, 0, 4294967296u64, 1.0]);
    check_mdp(file, &["5000000000 states is more than the supported maximum of 4294967295"]);
    let mut file = valid();
    file["transitions"][2] = json!([0, 1, 2, 1e300]);
    check_mdp(file, &["probability 1e300 is not in [0, 1]"]);
    check_mdp(with("initial", json!([1e300, 0.0, 0.0])), &["initial distribution sums to 1e300, expected 1"]);
    check_mdp(with("discount", json!(1e300)), &["discount 1e300 is not in [0, 1)"]);
    check_mdp(with("states", json!(0)), &["at least one state"]);
    check_mdp(with("features", json!({"n_features": 0, "rows": [[], [], []]})), &["features.n_features is 0"]);
    check_mdp(with("features", json!([[], [], []])), &["features[0] is empty"]);
    // Finite weights whose values overflow are bad input (exit 2), not a failure.
    // The message names the file the weights came from: the MDP file, or --weights.
    check_mdp(with("reward_weights", json!([1e308, 1e308])), &["bad.json: the reward weights", "overflow"]);
    let dir = scratch();
    let mdp = write(dir.path(), "ok.json", &valid().to_string());
    let huge = write(dir.path(), "huge.json", "[1e308, 1e308]");
    check_input_error(&["solve", "--mdp", &mdp, "--weights", &huge], &["huge.json: the reward weights", "overflow"]);
    check_mdp(with("actions", json!(-2)), &["actions", "invalid value: integer `-2`, expected a non-negative integer"]);
    check_mdp(with("states", json!(3.5)), &["states", "floating point `3.5`, expected a non-negative integer"]);
    // An integer literal beyond u64 reaches the reader as a float: named as too large.
    let huge = valid().to_string().replacen("\"states\":3", "\"states\":300000000000000000000000000000000", 1);
    assert!(huge.contains("300000000000000000000000000000000"), "{huge}");
    check_mdp_text(&huge, &["states: 3e32 is too large for a count or an index"]);
    check_mdp(with("states", json!("3")), &["states", "expected a non-negative integer"]);
    // A hundred bytes claiming 10^11 actions: an error, not an allocation failure.
    check_mdp(with("actions", json!(100_000_000_000u64)), &["transition row (state 0, action 2) is missing"]);
}

#[test]
fn bad_discounts() {
    check_mdp(with("discount", json!(1.0)), &["discount 1.0 is not in [0, 1)"]);
    check_mdp(with("discount", json!(1.5)), &["discount 1.5"]);
    check_mdp(with("discount", json!(-0.1)), &["discount -0.1"]);
    // Within [0, 1) but so near 1 that round-off takes over: refused, not solved wrong.
    check_mdp(with("discount", json!(0.999999999999)), &["discount 0.999999999999 is too close to 1", "0.99999999"]);
    check_mdp(with("discount", json!(0.9999999999999999)), &["discount 0.9999999999999999 is too close to 1"]);
    let dir = scratch();
    let edge = write(dir.path(), "edge.json", &with("discount", json!(0.99999999)).to_string());
    common::run_ok(&["solve", "--mdp", &edge, "--json"]);
}

#[test]
fn bad_features_and_weights() {
    check_mdp(with("features", json!([[1, 0], [0], [0, 0]])), &["features of state 1 have 1 values, expected 2"]);
    check_mdp(with("features", json!([[1, 0], [0, 1]])), &["features has 2 rows, expected 3"]);
    check_mdp(with("features", json!([[1, 0], [0, 2], [0, 0]])), &["feature 1 of state 1 is 2"]);
    check_mdp(with("reward_weights", json!([1, 2, 3])), &["reward_weights has 3 values, expected 2"]);
    let mut file = valid();
    file.as_object_mut().unwrap().remove("reward_weights");
    check_mdp(file.clone(), &["no reward_weights", "--weights"]);
    // `null` is a value of the wrong type (the schema says array), not the field's
    // absence: a black-box review found it read as "no reward_weights".
    check_mdp(with("reward_weights", Value::Null), &["reward_weights: invalid type: null, expected a sequence"]);
    let dir = scratch();
    let mdp = write(dir.path(), "mdp.json", &file.to_string());
    // Errors name the entry or the field, as the MDP file's do.
    for (text, needle) in [
        ("[1]", "weights has 1 values, expected 2"),
        ("", "empty"),
        ("\"w\"", "expected a json array"),
        ("{\"w\": 1}", "missing field `reward_weights`"),
        ("[0.5, \"-0.5\"]", "[1]: invalid type: string \"-0.5\""),
        ("{\"reward_weights\": null}", "reward_weights: invalid type: null"),
        ("{\"reward_weights\": [1, 2], \"reward_weights\": [1, 2]}", "duplicate field `reward_weights`"),
    ] {
        let w = write(dir.path(), "w.json", text);
        check_input_error(&["solve", "--mdp", &mdp, "--weights", &w], &["w.json", needle]);
    }
    let npy = dir.path().join("w.npy");
    std::fs::write(&npy, b"\x93NUMPY\x01\x00").unwrap();
    check_input_error(
        &["solve", "--mdp", &mdp, "--weights", npy.to_str().unwrap()],
        &["w.npy", "is a numpy .npy array"],
    );
}

#[test]
fn bad_initial_distributions() {
    check_mdp(with("initial", json!([0.5, 0.4, 0.0])), &["initial distribution sums to 0.9, expected 1"]);
    check_mdp(with("initial", json!([1.5, -0.5, 0.0])), &["initial distribution entry 1 is -0.5"]);
    check_mdp(with("initial", json!([1.0, 0.0])), &["initial distribution has 2 entries, expected 3"]);
}

#[test]
fn bad_npz_files() {
    let fixtures = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures");
    let check = |name: &str, needles: &[&str]| {
        check_input_error(&["solve", "--mdp", &format!("{fixtures}/{name}"), "--json"], needles);
    };
    check("bad_nan.npz", &["P[0, 1, 2] = NaN is not a probability"]);
    check("bad_negative.npz", &["P[1, 0, 0] = -0.2 is not a probability"]);
    check("bad_rowsum.npz", &["transition row (state 2, action 0) sums to 0.9"]);
    check("bad_discount.npz", &["discount 0.999999999999 is too close to 1"]);
    check("bad_zero_row.npz", &["row P[1, 3, :] sums to 0, expected 1"]);
    check("bad_shape.npz", &["array P has shape [2, 3, 4]"]);
    check("bad_missing.npz", &["no array \"phi\""]);
    check("bad_extra.npz", &["unknown array `reward_weight`", "`reward_weights`"]);
    check("bad_duplicate.npz", &["two entries are named \"discount.npy\""]);
    // A header claiming 3.2 GB over no data: refused from the shape where the process
    // may not have that much (here under `ulimit -v`), else as truncated.
    check("bad_huge.npz", &["array P: holds fewer values than its shape [1, 20000, 20000] needs"]);
    let limited = common::run_limited(2_000_000, &["solve", "--mdp", &format!("{fixtures}/bad_huge.npz")]);
    let stderr = String::from_utf8_lossy(&limited.stderr);
    assert_eq!(limited.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("array P: shape [1, 20000, 20000] needs 3.2 GB as float64, more than the 2.0 GB"),
        "{stderr}"
    );
    // An .npz MDP file serves as a weights file too (its reward_weights), as a JSON one does.
    let small = format!("{fixtures}/small.json");
    let own = common::run_ok(&["solve", "--mdp", &small, "--json"]);
    let from_npz = common::run_ok(&["solve", "--mdp", &small, "--json", "--weights", &format!("{fixtures}/small.npz")]);
    assert_eq!(own, from_npz);
    let from_json = common::run_ok(&["solve", "--mdp", &small, "--json", "--weights", &small]);
    assert_eq!(own, from_json);
    check_input_error(
        &["solve", "--mdp", &small, "--weights", &format!("{fixtures}/no_weights.npz")],
        &["no_weights.npz", "no reward_weights array"],
    );
    let dir = scratch();
    let bytes = std::fs::read(format!("{fixtures}/small.npz")).unwrap();
    let truncated = dir.path().join("truncated.npz");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    check_input_error(&["solve", "--mdp", truncated.to_str().unwrap()], &["truncated.npz"]);
}

#[test]
fn bad_gridworld_flags_write_nothing_and_keep_what_was_there() {
    let dir = scratch();
    let out = dir.path().join("grid.json");
    let out = out.to_str().unwrap();
    std::fs::write(out, "precious").unwrap();
    check_input_error(&["gridworld", "--slip", "1.5", "--out", out], &["--slip 1.5 is invalid"]);
    check_input_error(&["gridworld", "--size", "0", "--out", out], &["--size 0 is invalid"]);
    check_input_error(&["gridworld", "--size", "8", "--macrocell", "8", "--out", out], &["--macrocell 8 is invalid"]);
    check_input_error(&["gridworld", "--discount", "1", "--out", out], &["--discount 1 is invalid"]);
    check_input_error(
        &["gridworld", "--discount", "0.9999999999", "--out", out],
        &["--discount 0.9999999999 is too close to 1"],
    );
    check_input_error(&["gridworld", "--slip", "-0.1", "--out", out], &["--slip -0.1 is invalid"]);
    check_input_error(&["gridworld", "--slip", "-1e-2", "--out", out], &["--slip -0.01 is invalid"]);
    check_input_error(&["gridworld", "--size", "abc"], &["invalid value 'abc'"]);
    check_input_error(&["gridworld", "--size", "-1", "--out", out], &["invalid value '-1' for '--size"]);
    assert_eq!(std::fs::read_to_string(out).unwrap(), "precious");
    let missing_dir = dir.path().join("no/such/dir/grid.json");
    check_input_error(
        &["gridworld", "--size", "8", "--macrocell", "4", "--out", missing_dir.to_str().unwrap()],
        &["grid.json"],
    );
    let names: Vec<String> =
        std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
    assert_eq!(names, ["grid.json"], "no temporary or partial file is left");
    let _ = random_mdp;
}

/// `--out` through a symbolic link writes the file it points to (keeping its mode), a
/// device is written into and never replaced, and a directory is refused.
#[cfg(unix)]
#[test]
fn outputs_follow_links_and_write_into_devices() {
    use std::os::unix::fs::{FileTypeExt, PermissionsExt, symlink};
    let dir = scratch();
    let file = dir.path().join("grid.json");
    std::fs::write(&file, "old").unwrap();
    std::fs::set_permissions(&file, std::fs::Permissions::from_mode(0o600)).unwrap();
    let link = dir.path().join("link.json");
    symlink("grid.json", &link).unwrap();
    common::run_ok(&["gridworld", "--size", "4", "--macrocell", "2", "--out", link.to_str().unwrap()]);
    assert!(std::fs::symlink_metadata(&link).unwrap().file_type().is_symlink());
    let written: Value = serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
    assert_eq!(written["states"], 16);
    assert_eq!(std::fs::metadata(&file).unwrap().permissions().mode() & 0o777, 0o600);

    common::run_ok(&["gridworld", "--size", "4", "--macrocell", "2", "--out", "/dev/null"]);
    assert!(std::fs::metadata("/dev/null").unwrap().file_type().is_char_device());
    if std::path::Path::new("/dev/full").exists() {
        check_input_error(&["gridworld", "--size", "4", "--macrocell", "2", "--out", "/dev/full"], &["/dev/full"]);
        assert!(std::fs::metadata("/dev/full").unwrap().file_type().is_char_device());
    }
    // An existing file whose directory takes no new file: the error names the
    // directory, not a missing `--out`.
    if std::path::Path::new("/proc/version").exists() {
        check_input_error(
            &["gridworld", "--size", "4", "--macrocell", "2", "--out", "/proc/version"],
            &["/proc/version: cannot create a file in /proc"],
        );
    }
    let out = dir.path().to_str().unwrap();
    check_input_error(&["gridworld", "--size", "4", "--macrocell", "2", "--out", out], &["is a directory"]);
    let mut names: Vec<String> =
        std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
    names.sort();
    assert_eq!(names, ["grid.json", "link.json"], "no temporary file is left");
}

#[test]
fn sample_never_replaces_its_input() {
    let dir = scratch();
    let mdp = write(dir.path(), "mdp.json", &valid().to_string());
    let before = std::fs::read(&mdp).unwrap();
    check_input_error(
        &["sample", "--mdp", &mdp, "--trajectories", "2", "--out", &mdp],
        &["--out", "is the file given to --mdp"],
    );
    assert_eq!(std::fs::read(&mdp).unwrap(), before);
}

/// A scratch directory holding `grid.json`, a gridworld of `size` and `macrocell`.
#[cfg(unix)]
fn scratch_gridworld(size: &str, macrocell: &str) -> (tempfile::TempDir, std::path::PathBuf) {
    let dir = scratch();
    let grid = dir.path().join("grid.json");
    common::run_ok(&["gridworld", "--size", size, "--macrocell", macrocell, "--out", grid.to_str().unwrap()]);
    (dir, grid)
}

/// SIGTERM while `sample` writes into a FIFO that nobody reads: the finished file waits
/// in a private directory of `$TMPDIR` while opening the FIFO blocks, for ever, so the
/// signal always arrives during the write. The directory is removed and the process
/// ends by the signal.
#[cfg(unix)]
#[test]
fn a_signal_during_a_write_removes_its_private_directory() {
    let (dir, grid) = scratch_gridworld("8", "4");
    common::check_signal_during_fifo_write(
        dir.path(),
        &["sample", "--mdp", grid.to_str().unwrap(), "--trajectories", "10"],
    );
}

/// SIGTERM while `sample` writes a regular file: whatever the moment, no partial
/// temporary file is left beside `--out`, which holds the old file or the whole new
/// one. The write is caught in the act where possible: once the temporary file has
/// content the process is stopped (SIGSTOP), and if the file is still there, SIGTERM is
/// sent with SIGCONT. (The writer may still finish first: the file is then whole.)
#[cfg(unix)]
#[test]
fn a_signal_during_a_write_leaves_no_partial_file() {
    let (dir, grid) = scratch_gridworld("32", "8");
    let args = ["sample", "--mdp", grid.to_str().unwrap(), "--trajectories", "5000", "--horizon", "1000"];
    common::check_signal_during_file_write(&args, &dir.path().join("demos.json"), |demos| {
        assert_eq!(demos["trajectories"].as_array().unwrap().len(), 5000);
    });
}

/// Progress and notes go to standard error; when it is gone (a pipe nobody reads, a
/// full disk) the command still does its work and exits as it would, instead of
/// panicking in `eprintln!`.
#[test]
fn a_gone_standard_error_does_not_crash_a_command() {
    use std::process::{Command, Stdio};
    let dir = scratch();
    let mdp = write(dir.path(), "m.json", &valid().to_string());
    let out = dir.path().join("t.json");
    let out = out.to_str().unwrap();
    let commands: [&[&str]; 2] = [
        &["learn", "--mdp", &mdp, "--exact-expert", "--epsilon", "0", "--max-iterations", "3"],
        &["sample", "--mdp", &mdp, "--trajectories", "2", "--seed", "1", "--out", out],
    ];
    let bin = env!("CARGO_BIN_EXE_apprentice");
    for args in commands {
        // A pipe whose reading end is closed before the command writes: EPIPE.
        let mut child = Command::new(bin).args(args).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
        drop(child.stderr.take());
        let output = child.wait_with_output().unwrap();
        assert!(output.status.success(), "{args:?}: {:?}", output.status);
        // /dev/full: ENOSPC.
        if std::path::Path::new("/dev/full").exists() {
            let full = std::fs::OpenOptions::new().write(true).open("/dev/full").unwrap();
            let output = Command::new(bin).args(args).stderr(full).output().unwrap();
            assert!(output.status.success(), "{args:?}: {:?}", output.status);
        }
    }
    // The learn's summary still reaches standard output, and sample's file is whole.
    let mut child = Command::new(bin).args(commands[0]).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    drop(child.stderr.take());
    let output = child.wait_with_output().unwrap();
    assert!(String::from_utf8_lossy(&output.stdout).contains("final t = "), "{output:?}");
    let written: Value = serde_json::from_str(&std::fs::read_to_string(out).unwrap()).unwrap();
    assert_eq!(written["trajectories"].as_array().map(Vec::len), Some(2), "{written}");
}
