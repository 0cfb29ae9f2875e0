//! The terminal game of `apprentice highway drive`, played through a pseudo-terminal:
//! `script` (util-linux, in Debian's essential `bsdutils`, so on every machine this
//! project runs on) gives the game a terminal, and the test types keys into it.
#![cfg(unix)]

use std::io::{Read, Write};
use std::path::Path;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The game running in a pseudo-terminal, with everything it drew so far.
struct Game {
    child: Child,
    keys: ChildStdin,
    screen: Arc<Mutex<Vec<u8>>>,
}

impl Game {
    /// Starts `apprentice highway drive --out OUT ARGS...` in a terminal.
    fn start(out: &Path, args: &[&str]) -> Game {
        let mut command = vec![env!("CARGO_BIN_EXE_apprentice").to_owned(), "highway".into(), "drive".into()];
        command.extend(["--out".to_owned(), out.to_str().unwrap().to_owned()]);
        command.extend(args.iter().map(|a| a.to_string()));
        assert!(command.iter().all(|a| !a.contains(['\'', ' '])), "paths must not need quoting: {command:?}");
        let mut child = Command::new("script")
            .args(["-q", "-e", "-c", &command.join(" "), "/dev/null"])
            .env("TERM", "xterm-256color")
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("`script` (util-linux) runs");
        let keys = child.stdin.take().unwrap();
        let mut stdout = child.stdout.take().unwrap();
        let screen = Arc::new(Mutex::new(Vec::new()));
        let sink = Arc::clone(&screen);
        std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            while let Ok(n) = stdout.read(&mut buf) {
                if n == 0 {
                    break;
                }
                sink.lock().unwrap().extend_from_slice(&buf[..n]);
            }
        });
        Game { child, keys, screen }
    }

    fn screen(&self) -> String {
        String::from_utf8_lossy(&self.screen.lock().unwrap()).into_owned()
    }

    /// Waits until the game has drawn `text`.
    #[track_caller]
    fn wait_for(&self, text: &str) {
        let deadline = Instant::now() + Duration::from_secs(20);
        while !self.screen().contains(text) {
            assert!(Instant::now() < deadline, "the game never showed {text:?}; it showed:\n{}", self.screen());
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    fn press(&mut self, keys: &[u8]) {
        self.keys.write_all(keys).unwrap();
        self.keys.flush().unwrap();
    }

    /// Waits for the game to end; returns everything it wrote to the terminal (its
    /// standard output and error both go there).
    #[track_caller]
    fn finish(self) -> String {
        let (status, shown) = self.finish_with_status();
        assert!(status.success(), "the game failed ({status}):\n{shown}");
        shown
    }

    /// Waits for the game to end; returns its exit status (`script -e` passes it on) and
    /// everything it wrote to the terminal.
    #[track_caller]
    fn finish_with_status(mut self) -> (std::process::ExitStatus, String) {
        let deadline = Instant::now() + Duration::from_secs(20);
        let status = loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                break status;
            }
            if Instant::now() > deadline {
                let _ = self.child.kill();
                panic!("the game did not end; it showed:\n{}", self.screen());
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        let mut stderr = String::new();
        self.child.stderr.take().unwrap().read_to_string(&mut stderr).unwrap();
        (status, format!("{stderr}{}", self.screen()))
    }
}

/// The actions of the recorded drive.
fn actions(out: &Path) -> Vec<u64> {
    let file: serde_json::Value = serde_json::from_slice(&std::fs::read(out).unwrap()).unwrap();
    let t = &file["trajectories"][0];
    let n = t["states"].as_array().unwrap().len();
    assert_eq!(t["features"].as_array().unwrap().len(), n);
    t["actions"].as_array().unwrap().iter().map(|a| a.as_u64().unwrap()).collect()
}

#[test]
fn a_person_drives_and_ctrl_c_ends_the_drive_and_saves_it() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("drive.json");
    let mut game = Game::start(&out, &["--seconds", "30", "--seed", "4"]);
    game.wait_for("press 1-5");
    assert!(game.screen().contains('@'), "our car is drawn");
    game.press(b"4"); // start, steering to the right lane
    game.wait_for("steering to: right");
    std::thread::sleep(Duration::from_millis(600));
    game.press(b"\x1b[D"); // left arrow: one lane over, the middle lane
    game.wait_for("steering to: middle");
    std::thread::sleep(Duration::from_millis(400));
    game.press(b"\x03"); // Ctrl-C
    let shown = game.finish();
    assert!(shown.contains("wrote a drive of"), "{shown}");
    let actions = actions(&out);
    assert!((5..250).contains(&actions.len()), "ended early: {} ticks", actions.len());
    let first_middle = actions.iter().position(|&a| a == 2).expect("steered to the middle");
    assert!(first_middle >= 3, "{actions:?}");
    assert!(actions[..first_middle].iter().all(|&a| a == 3) && actions[first_middle..].iter().all(|&a| a == 2));
}

#[test]
fn a_drive_runs_to_its_end_or_until_escape() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("full.json");
    let mut game = Game::start(&out, &["--seconds", "1"]);
    game.wait_for("press 1-5");
    game.press(b" "); // start in the start lane
    game.finish();
    assert_eq!(actions(&out), vec![2; 10], "1 s is 10 ticks, all in the middle lane");

    let out = dir.path().join("esc.json");
    let mut game = Game::start(&out, &["--seconds", "60"]);
    game.wait_for("press 1-5");
    game.press(b"1");
    game.wait_for("steering to: offroad-left");
    std::thread::sleep(Duration::from_millis(300));
    game.press(b"\x1b");
    game.finish();
    let actions = actions(&out);
    assert!(!actions.is_empty() && actions.len() < 200 && actions.iter().all(|&a| a == 0), "{actions:?}");

    // Escape before the start: nothing driven, nothing written.
    let out = dir.path().join("none.json");
    let mut game = Game::start(&out, &[]);
    game.wait_for("press 1-5");
    game.press(b"q");
    let shown = game.finish();
    assert!(shown.contains("nothing written") && !out.exists(), "{shown}");
}

/// The pid of the one `apprentice` process below `script`'s. `script -c` runs the
/// command through `$SHELL -c`: bash execs it, so it is `script`'s child, but dash (or
/// no `$SHELL`, so `/bin/sh`) forks it, so it is a grandchild. Hence the whole tree,
/// read from each process's parent in `/proc/PID/stat`.
fn apprentice_pid(script: u32) -> u32 {
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let processes = processes();
        let mut below = vec![script];
        let mut found = None;
        while let Some(parent) = below.pop() {
            for (pid, _, name) in processes.iter().filter(|(_, ppid, _)| *ppid == parent) {
                if name == "apprentice" {
                    found = Some(*pid);
                }
                below.push(*pid);
            }
        }
        if let Some(pid) = found {
            return pid;
        }
        assert!(Instant::now() < deadline, "no apprentice process below script ({script})");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Every process's (pid, parent pid, name), from `/proc/PID/stat`: `pid (name) state
/// ppid ...`, where the name may itself hold spaces or parentheses.
fn processes() -> Vec<(u32, u32, String)> {
    let Ok(entries) = std::fs::read_dir("/proc") else { return Vec::new() };
    entries
        .filter_map(|entry| {
            let pid: u32 = entry.ok()?.file_name().to_str()?.parse().ok()?;
            let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
            let (open, close) = (stat.find('(')?, stat.rfind(')')?);
            let ppid = stat[close + 1..].split_whitespace().nth(1)?.parse().ok()?;
            Some((pid, ppid, stat[open + 1..close].to_owned()))
        })
        .collect()
}

#[test]
fn sigterm_ends_the_drive_restores_the_terminal_and_saves_the_drive() {
    let dir = tempfile::tempdir().unwrap();
    use rustix::process::{Pid, Signal, kill_process};
    for (signal, name, code) in [(Signal::TERM, "SIGTERM", 143), (Signal::HUP, "SIGHUP", 129)] {
        let out = dir.path().join(format!("{name}.json"));
        let mut game = Game::start(&out, &["--seconds", "60"]);
        let pid = apprentice_pid(game.child.id());
        game.wait_for("press 1-5");
        game.press(b"4");
        game.wait_for("steering to: right");
        std::thread::sleep(Duration::from_millis(400));
        kill_process(Pid::from_raw(pid as i32).expect("a positive pid"), signal).expect("the signal is sent");
        let (status, shown) = game.finish_with_status();
        // Saved, and the exit code a shell gives a process the signal killed.
        assert_eq!(status.code(), Some(code), "{shown}");
        assert!(shown.contains(&format!("the drive was ended by {name}")), "{shown}");
        // The alternate screen is left (and the cursor shown) before the last words.
        let left = shown.rfind("\x1b[?1049l").expect("the alternate screen is left");
        assert!(shown[left..].contains("wrote a drive of"), "{shown}");
        let actions = actions(&out);
        assert!(!actions.is_empty() && actions.len() < 300 && actions.iter().all(|&a| a == 3), "{actions:?}");
    }
}

#[test]
fn a_terminal_too_small_for_the_frame_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("small.json");
    let command = format!(
        "stty rows 10 cols 30; {} highway drive --out {}",
        env!("CARGO_BIN_EXE_apprentice"),
        out.to_str().unwrap()
    );
    assert!(!command.contains('\''), "paths must not need quoting: {command}");
    let output = Command::new("script")
        .args(["-q", "-e", "-c", &command, "/dev/null"])
        .env("TERM", "xterm-256color")
        .stdin(Stdio::null())
        .output()
        .expect("`script` (util-linux) runs");
    let shown = String::from_utf8_lossy(&output.stdout);
    assert_eq!(output.status.code(), Some(2), "{shown}");
    assert!(shown.contains("the terminal has 30 columns and 10 lines; the drive needs 62 x 24"), "{shown}");
    assert!(!out.exists());
}
