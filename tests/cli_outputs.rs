//! Output files (`--out`): never the input, whatever path, link or descriptor names
//! it, and written under the longest name the file system takes. Descriptors, links and
//! name lengths as Unix has them.
#![cfg(unix)]

mod common;

use std::process::{Command, Output, Stdio};

use common::{check_input_error, run_ok, scratch, write};

/// Runs `apprentice ARGS...` with the given stdin and stdout (stderr captured).
fn run_with(args: &[&str], stdin: Stdio, stdout: Stdio) -> Output {
    Command::new(env!("CARGO_BIN_EXE_apprentice"))
        .args(args)
        .stdin(stdin)
        .stdout(stdout)
        .stderr(Stdio::piped())
        .output()
        .expect("the binary runs")
}

fn open(path: &str) -> Stdio {
    Stdio::from(std::fs::File::open(path).unwrap())
}

fn appending(path: &str) -> Stdio {
    Stdio::from(std::fs::OpenOptions::new().append(true).open(path).unwrap())
}

/// A demonstrations file of one trajectory of 2 steps of `common::valid_mdp`.
#[track_caller]
fn assert_demos(bytes: &[u8]) {
    let demos: serde_json::Value = serde_json::from_slice(bytes).expect("a JSON demonstrations file");
    let trajectories = demos["trajectories"].as_array().expect("trajectories");
    assert_eq!(trajectories.len(), 1);
    assert_eq!(trajectories[0]["states"].as_array().unwrap().len(), 2);
}

const SAMPLE: [&str; 5] = ["sample", "--trajectories", "1", "--horizon", "2"];

fn sample<'a>(mdp: &'a str, out: &'a str) -> Vec<&'a str> {
    let mut args = SAMPLE.to_vec();
    args.extend(["--mdp", mdp, "--out", out]);
    args
}

/// `--mdp /dev/stdin --out /dev/stdin < mdp.json` used to append the demonstrations to
/// `mdp.json`: the output is the input through a descriptor.
#[test]
fn the_input_through_a_descriptor_is_not_written() {
    let dir = scratch();
    let mdp = write(dir.path(), "victim.json", &common::valid_mdp().to_string());
    let before = std::fs::read(&mdp).unwrap();
    let mut outs = vec!["/dev/stdin", "/dev/fd/0"];
    if cfg!(target_os = "linux") {
        outs.push("/proc/self/fd/0");
    }
    for out in outs {
        // The input read through the descriptor, or by its name.
        for input in ["/dev/stdin", mdp.as_str()] {
            let output = run_with(&sample(input, out), open(&mdp), Stdio::piped());
            common::check_refused(
                &output,
                "sample",
                &[&format!("--out {out} is the file given to --mdp ({input})"), "give another output file"],
            );
            assert!(output.stdout.is_empty());
            assert_eq!(std::fs::read(&mdp).unwrap(), before, "--mdp {input} --out {out}");
        }
    }
    // The file by its name, the input through the descriptor.
    let output = run_with(&sample("/dev/stdin", &mdp), open(&mdp), Stdio::piped());
    common::check_refused(&output, "sample", &["is the file given to --mdp (/dev/stdin)"]);
    // `--out /dev/stdout >> mdp.json`.
    let output = run_with(&sample(&mdp, "/dev/stdout"), Stdio::null(), appending(&mdp));
    common::check_refused(&output, "sample", &["--out /dev/stdout is the file given to --mdp"]);
    assert_eq!(std::fs::read(&mdp).unwrap(), before);
    let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(names, ["victim.json"], "no temporary file is left");
}

/// The input under another name (a hard link, a symbolic one) is the input.
#[test]
fn the_input_under_another_name_is_not_written() {
    let dir = scratch();
    let mdp = write(dir.path(), "mdp.json", &common::valid_mdp().to_string());
    let before = std::fs::read(&mdp).unwrap();
    let hard = dir.path().join("hard.json");
    std::fs::hard_link(&mdp, &hard).unwrap();
    let soft = dir.path().join("soft.json");
    std::os::unix::fs::symlink("mdp.json", &soft).unwrap();
    for alias in [&hard, &soft] {
        let alias = alias.to_str().unwrap();
        check_input_error(&sample(&mdp, alias), &[&format!("--out {alias} is the file given to --mdp ({mdp})")]);
        check_input_error(&sample(alias, &mdp), &[&format!("--out {mdp} is the file given to --mdp ({alias})")]);
    }
    assert_eq!(std::fs::read(&mdp).unwrap(), before);
    assert_eq!(std::fs::read(&hard).unwrap(), before);
    // Another file is written as before.
    let out = dir.path().join("demos.json");
    run_ok(&sample(&hard.to_string_lossy(), out.to_str().unwrap()));
    assert_demos(&std::fs::read(&out).unwrap());
}

/// Descriptors and devices that are not the input are written into as before.
#[test]
fn descriptors_that_are_not_the_input_are_written() {
    let dir = scratch();
    let mdp = write(dir.path(), "mdp.json", &common::valid_mdp().to_string());
    // The input on stdin, the output to a pipe on stdout.
    let output = run_with(&sample("/dev/stdin", "/dev/stdout"), open(&mdp), Stdio::piped());
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    assert_demos(&output.stdout);
    // Appended to another file (`>> log`).
    let log = write(dir.path(), "log.txt", "line1\n");
    let output = run_with(&sample("/dev/stdin", "/dev/stdout"), open(&mdp), appending(&log));
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let written = std::fs::read(&log).unwrap();
    assert!(written.starts_with(b"line1\n"));
    assert_demos(&written[6..]);
    // Into another file open on stdin, and into /dev/null.
    let other = write(dir.path(), "other.txt", "");
    let output = run_with(&sample(&mdp, "/dev/stdin"), open(&other), Stdio::null());
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    assert_demos(&std::fs::read(&other).unwrap());
    run_ok(&sample(&mdp, "/dev/null"));
    // A character device is not the input even when it is read from: `/dev/null` on
    // both sides fails on the (empty) MDP, not on the output.
    let output = run_with(&sample("/dev/stdin", "/dev/stdout"), Stdio::null(), Stdio::null());
    common::check_refused(&output, "sample", &["/dev/stdin"]);
    assert!(!String::from_utf8_lossy(&output.stderr).contains("is the file given to"));
}

/// At a terminal, `--mdp /dev/stdin --out /dev/stdout` reads the MDP typed in and
/// writes the demonstrations to the same terminal: `script` (util-linux, see
/// `tests/highway_terminal.rs`) gives the command one.
#[cfg(target_os = "linux")]
#[test]
fn a_terminal_is_both_input_and_output() {
    use std::io::Write;
    let binary = env!("CARGO_BIN_EXE_apprentice");
    assert!(!binary.contains(['\'', '"', ' ']), "the path must not need quoting: {binary}");
    let command = format!("{binary} sample --mdp /dev/stdin --trajectories 1 --horizon 2 --out /dev/stdout");
    let mut child = Command::new("script")
        .args(["-q", "-e", "-c", &command, "/dev/null"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("`script` (util-linux) runs");
    let mut keys = child.stdin.take().unwrap();
    // One line (a terminal's line is at most 4096 bytes), then Ctrl-D: the end of the input.
    let mdp = common::valid_mdp().to_string();
    assert!(mdp.len() < 4000);
    keys.write_all(format!("{mdp}\n\x04").as_bytes()).unwrap();
    keys.flush().unwrap();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(30);
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        assert!(std::time::Instant::now() < deadline, "the command did not end");
        std::thread::sleep(std::time::Duration::from_millis(20));
    };
    drop(keys);
    let output = child.wait_with_output().unwrap();
    let screen = String::from_utf8_lossy(&output.stdout);
    assert!(status.success(), "exit {status}: {screen}");
    assert!(screen.contains("{\"trajectories\":[{\"states\":["), "{screen}");
    assert!(screen.contains("wrote 1 trajectories of 2 steps to /dev/stdout"), "{screen}");
}

/// A 255-byte file name (most file systems' longest) is written, new or over an old
/// file, with nothing left beside it (its temporary file used to have a longer name,
/// refused). One byte more gets a clear error, and nothing is created.
#[test]
fn the_longest_file_names_are_written() {
    let dir = scratch();
    let mdp = write(dir.path(), "mdp.json", &common::valid_mdp().to_string());
    // ASCII, and 2-byte characters (the name cut at a character boundary).
    for stem in ["a".repeat(250), "\u{e9}".repeat(125)] {
        let name = format!("{stem}.json");
        assert_eq!(name.len(), 255);
        let out = dir.path().join(&name);
        let out = out.to_str().unwrap();
        for _new_then_old in 0..2 {
            run_ok(&sample(&mdp, out));
            assert_demos(&std::fs::read(out).unwrap());
        }
        let names = std::fs::read_dir(dir.path()).unwrap().count();
        assert_eq!(names, 2, "no temporary file is left");
        std::fs::remove_file(out).unwrap();
    }
    let too_long = dir.path().join(format!("{}.json", "a".repeat(251)));
    let too_long = too_long.to_str().unwrap();
    check_input_error(&sample(&mdp, too_long), &[too_long, "too long"]);
    let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(names, ["mdp.json"]);
}
