//! Bad input to `apprentice highway`: one line on stderr, exit code 2, nothing written;
//! and a scripted drive ended by a signal while it writes leaves no partial file.

mod common;

use common::{check_input_error, run_ok, scratch, write};

#[track_caller]
fn check_drive(dir: &std::path::Path, extra: &[&str], needles: &[&str]) {
    let out = dir.join("demo.json");
    let out = out.to_str().unwrap();
    let mut args = vec!["highway", "drive", "--out", out];
    args.extend_from_slice(extra);
    check_input_error(&args, needles);
    assert!(!dir.join("demo.json").exists(), "apprentice {args:?} wrote a file");
}

#[test]
fn bad_scripts() {
    let dir = scratch();
    let d = dir.path();
    check_drive(d, &["--script", "/nonexistent/drive.txt"], &["/nonexistent/drive.txt", "No such file"]);
    let garbled = d.join("garbled.txt");
    std::fs::write(&garbled, [0xff, 0xfe, 0x00, 0x81, b'\n']).unwrap();
    check_drive(d, &["--script", garbled.to_str().unwrap()], &["garbled.txt", "not a text file"]);
    let unknown = write(d, "unknown.txt", "right\nright\nleft-lane\n");
    check_drive(d, &["--script", &unknown], &["unknown.txt", "line 3", "\"left-lane\"", "offroad-left"]);
    // A byte order mark is skipped at the start only.
    let late_bom = write(d, "late_bom.txt", "\u{feff}right\n\u{feff}left\n");
    check_drive(d, &["--script", &late_bom], &["late_bom.txt", "line 2", "\"\\u{feff}left\""]);
    let empty = write(d, "empty.txt", "# nothing but a comment\n\n");
    check_drive(d, &["--script", &empty], &["empty.txt", "no action"]);
    check_drive(d, &["--script", d.to_str().unwrap()], &[d.to_str().unwrap()]);
}

#[test]
fn bad_durations_and_outputs() {
    let dir = scratch();
    let d = dir.path();
    let script = write(d, "ok.txt", "right\n");
    for (seconds, shown) in
        [("0", "0"), ("-3", "-3"), ("-1e-3", "-0.001"), ("nan", "NaN"), ("inf", "inf"), ("5000", "5000")]
    {
        check_drive(d, &["--script", &script, "--seconds", seconds], &["--seconds", shown]);
    }
    check_drive(d, &["--script", &script, "--seconds", "abc"], &["--seconds", "abc"]);
    check_input_error(
        &["highway", "drive", "--script", &script, "--out", "/nonexistent/dir/demo.json"],
        &["/nonexistent/dir", "does not exist"],
    );
    // Without a script the drive needs a terminal; tests run without one.
    check_drive(d, &[], &["terminal", "--script"]);
    check_input_error(&["highway", "drive"], &["--out"]);
}

#[test]
fn bad_demonstrations() {
    let dir = scratch();
    let d = dir.path();
    let learn = |demo: &str, needles: &[&str]| check_input_error(&["highway", "learn", "--demo", demo], needles);
    learn("/nonexistent/demo.json", &["/nonexistent/demo.json", "No such file"]);
    learn(&write(d, "truncated.json", "{\"trajectories\": [{\"states\": [1, 2"), &["truncated.json"]);
    learn(&write(d, "huge.json", r#"{"trajectories": [{"states": [86515]}]}"#), &["huge.json", "86515"]);
    // A drive whose features were edited (or recorded by another simulator).
    let script = write(d, "s.txt", "right right right\n");
    let out = d.join("demo.json");
    run_ok(&["highway", "drive", "--out", out.to_str().unwrap(), "--script", &script]);
    let mut file: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    file["trajectories"][0]["features"][1][0] = serde_json::json!(1.0);
    let tampered = write(d, "tampered.json", &file.to_string());
    learn(&tampered, &["tampered.json", "step 1", "recorded features"]);
    file["trajectories"][0]["features"][1] = serde_json::json!([1.0, 0.0]);
    let short = write(d, "short.json", &file.to_string());
    learn(&short, &["short.json", "step 1", "expected 15"]);
}

#[test]
fn outputs_are_checked_before_the_work_and_never_replace_an_input() {
    let dir = scratch();
    let d = dir.path();
    let script = write(d, "script.txt", "right right\n");
    // `--out` is the script: refused, and the script is as it was.
    check_input_error(
        &["highway", "drive", "--out", &script, "--script", &script],
        &["--out", "is the file given to --script", "give another output file"],
    );
    assert_eq!(std::fs::read_to_string(&script).unwrap(), "right right\n");
    // Through a link too.
    #[cfg(unix)]
    {
        let link = d.join("link.txt");
        std::os::unix::fs::symlink(&script, &link).unwrap();
        check_input_error(
            &["highway", "drive", "--out", link.to_str().unwrap(), "--script", &script],
            &["is the file given to --script"],
        );
        // A dangling link into a directory that does not exist: refused before the drive.
        let dangling = d.join("dangling.json");
        std::os::unix::fs::symlink("/nonexistent/dir/zz.json", &dangling).unwrap();
        check_input_error(
            &["highway", "drive", "--out", dangling.to_str().unwrap(), "--script", &script],
            &["dangling.json", "/nonexistent/dir", "does not exist"],
        );
    }
    // A path under a regular file cannot be created: refused before the drive.
    check_input_error(
        &["highway", "drive", "--out", &format!("{script}/demo.json"), "--script", &script],
        &["script.txt/demo.json"],
    );
    // Shorter than one tick.
    check_drive(d, &["--script", &script, "--seconds", "0.04"], &["--seconds 0.04", "shorter than one tick"]);

    let out = d.join("demo.json");
    run_ok(&["highway", "drive", "--out", out.to_str().unwrap(), "--script", &script]);
    let demo = std::fs::read(&out).unwrap();
    let path = out.to_str().unwrap();
    check_input_error(
        &["highway", "learn", "--demo", path, "--render", path],
        &["--render", "is the file given to --demo"],
    );
    check_input_error(&["highway", "learn", "--demo", path, "--iterations", "0"], &["--iterations", "at least 1"]);
    check_input_error(&["highway", "learn", "--demo", path, "--render", &format!("{script}/x.gif")], &["x.gif"]);
    let png = d.join("drive.png");
    check_input_error(
        &["highway", "learn", "--demo", path, "--render", png.to_str().unwrap()],
        &["--render", "drive.png", "must end in .gif, not .png"],
    );
    assert!(!png.exists());
    assert_eq!(std::fs::read(&out).unwrap(), demo);
}

/// SIGTERM while a scripted drive writes into a FIFO that nobody reads (as
/// `tests/cli_errors.rs` does for `sample`): the finished drive waits in a private
/// directory of `$TMPDIR` while opening the FIFO blocks, for ever, so the signal always
/// arrives during the write. The directory is removed and the process ends by the
/// signal.
#[cfg(unix)]
#[test]
fn a_signal_during_a_scripted_drive_s_write_removes_its_private_directory() {
    let dir = scratch();
    let script = write(dir.path(), "script.txt", "right right left\n");
    common::check_signal_during_fifo_write(dir.path(), &["highway", "drive", "--script", &script]);
}

/// SIGTERM while a scripted drive writes a regular file: whatever the moment, no partial
/// temporary file is left beside `--out`, which holds the old file or the whole new
/// drive. The write is caught in the act where possible (as `tests/cli_errors.rs` does
/// for `sample`): once the temporary file has content the process is stopped
/// (SIGSTOP), and if the file is still there, SIGTERM is sent with SIGCONT. (The writer
/// may still finish first: the file is then whole.)
#[cfg(unix)]
#[test]
fn a_signal_during_a_scripted_drive_s_write_leaves_no_partial_file() {
    let dir = scratch();
    // The longest drive, 36,000 ticks: a file of a few MB.
    let script = write(dir.path(), "script.txt", &"right left\n".repeat(18_000));
    let args = ["highway", "drive", "--seconds", "3600", "--script", &script];
    common::check_signal_during_file_write(&args, &dir.path().join("demo.json"), |demo| {
        assert_eq!(demo["trajectories"][0]["states"].as_array().unwrap().len(), 36_000);
    });
}
