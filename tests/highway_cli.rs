//! `apprentice highway drive --script` and `apprentice highway learn`: a scripted drive
//! is recorded in the demonstrations format, and learning from an all-`right` drive
//! gives a right-lane driver.

mod common;

use common::{run_ok, scratch, write};
use serde_json::Value;

/// A script of `n` copies of `action`, one per line.
fn script(action: &str, n: usize) -> String {
    format!("{}\n", vec![action; n].join("\n"))
}

/// Drives `script_text` and returns the recorded file.
#[track_caller]
fn drive(dir: &std::path::Path, script_text: &str, extra: &[&str]) -> Value {
    let script = write(dir, "drive.txt", script_text);
    let out = dir.join("demo.json");
    let out = out.to_str().unwrap();
    let mut args = vec!["highway", "drive", "--out", out, "--script", &script];
    args.extend_from_slice(extra);
    run_ok(&args);
    serde_json::from_slice(&std::fs::read(out).unwrap()).unwrap()
}

#[test]
fn a_scripted_drive_is_a_demonstration_with_features() {
    let dir = scratch();
    let file =
        drive(dir.path(), "# warm up\nmiddle middle\nleft  # a comment\n\noffroad-left offroad-right right\n", &[]);
    let t = &file["trajectories"][0];
    let actions: Vec<u64> = t["actions"].as_array().unwrap().iter().map(|a| a.as_u64().unwrap()).collect();
    assert_eq!(actions, [2, 2, 1, 0, 4, 3], "the drive ends with the script");
    assert_eq!(t["states"].as_array().unwrap().len(), 6);
    let features = t["features"].as_array().unwrap();
    assert_eq!(features.len(), 6);
    for row in features {
        let row: Vec<f64> = row.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        assert_eq!(row.len(), 15);
        // exactly one lane indicator, at most one distance indicator
        assert!((row[..5].iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert!(row[5..].iter().sum::<f64>() <= 1.0 + 1e-12);
    }
    // We start in the middle lane and move one sideways position per tick.
    assert!((features[0][2].as_f64().unwrap() - 1.0).abs() < 1e-12);
    // A leading UTF-8 byte order mark (as some editors save text) is skipped.
    let file = drive(dir.path(), "\u{feff}right left\n", &[]);
    let actions: Vec<u64> =
        file["trajectories"][0]["actions"].as_array().unwrap().iter().map(|a| a.as_u64().unwrap()).collect();
    assert_eq!(actions, [3, 1]);
    // --seconds cuts a longer script: 1.5 s is 15 ticks.
    let file = drive(dir.path(), &script("left", 100), &["--seconds", "1.5"]);
    assert_eq!(file["trajectories"][0]["states"].as_array().unwrap().len(), 15);
}

#[test]
fn an_all_right_drive_learns_a_right_lane_driver() {
    let dir = scratch();
    drive(dir.path(), &script("right", 1200), &["--seed", "3"]);
    let demo = dir.path().join("demo.json");
    let gif = dir.path().join("learned.gif");
    let out = run_ok(&[
        "highway",
        "learn",
        "--demo",
        demo.to_str().unwrap(),
        "--json",
        "--iterations",
        "4",
        "--render",
        gif.to_str().unwrap(),
    ]);
    let row: Value = serde_json::from_str(&out).unwrap();
    let names = ["collision", "offroad-left", "left-lane", "middle-lane", "right-lane", "offroad-right"];
    for part in ["expert", "learned", "weights"] {
        let keys: Vec<&str> = row[part].as_object().unwrap().keys().map(String::as_str).collect();
        assert_eq!(keys.len(), 6, "{part}: {keys:?}");
        assert!(names.iter().all(|n| keys.contains(n)), "{part}: {keys:?}");
    }
    let get = |part: &str, name: &str| row[part][name].as_f64().unwrap();
    // The first two ticks are spent leaving the middle lane: 1 - gamma^2 = 0.0199.
    assert!(get("expert", "right-lane") > 0.97, "{row}");
    assert!(get("learned", "right-lane") > 0.9, "{row}");
    assert!(get("weights", "right-lane") > 0.0, "{row}");
    for name in names {
        assert!((get("expert", name) - get("learned", name)).abs() <= 0.05, "{name}: {row}");
    }
    let bytes = std::fs::read(&gif).unwrap();
    assert_eq!(&bytes[..6], b"GIF89a");
}

/// `learn --demo` reads its file once: a pipe (`<(cat demo.json)`, `/dev/stdin`) gives
/// the same row as the file itself.
#[cfg(unix)]
#[test]
fn a_demonstration_can_come_through_a_pipe() {
    use std::io::Write;
    use std::process::{Command, Stdio};
    let dir = scratch();
    drive(dir.path(), &script("right", 40), &[]);
    let demo = dir.path().join("demo.json");
    let args = ["highway", "learn", "--json", "--iterations", "1", "--demo"];
    let from_file = run_ok(&[&args[..], &[demo.to_str().unwrap()]].concat());
    let mut child = Command::new(env!("CARGO_BIN_EXE_apprentice"))
        .args(args)
        .arg("/dev/stdin")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let bytes = std::fs::read(&demo).unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let feeder = std::thread::spawn(move || stdin.write_all(&bytes));
    let output = child.wait_with_output().unwrap();
    assert!(output.status.success(), "learn from a pipe failed: {}", String::from_utf8_lossy(&output.stderr));
    feeder.join().unwrap().expect("the whole file went into the pipe");
    assert_eq!(String::from_utf8(output.stdout).unwrap(), from_file);
}
