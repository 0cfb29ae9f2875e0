//! `cargo xtask reproduce-figures --quick` end to end: shards merged by concatenation
//! give the same tables as one run, whatever the thread count, and a rerun reuses
//! the finished runs.

use std::path::Path;
use std::process::Command;

/// Runs the quick Figures 3 and 4 (Table 1 has its own tests and takes a minute).
fn reproduce(out: &Path, extra: &[&str], threads: &str) -> String {
    let mut stderr = String::new();
    for only in ["fig3", "fig4"] {
        let output = Command::new(env!("CARGO_BIN_EXE_xtask"))
            .args(["reproduce-figures", "--quick", "--only", only, "--out", out.to_str().unwrap()])
            .args(extra)
            .env("RAYON_NUM_THREADS", threads)
            .output()
            .expect("xtask runs");
        let err = String::from_utf8_lossy(&output.stderr);
        assert!(output.status.success(), "reproduce-figures failed: {err}");
        stderr.push_str(&err);
    }
    stderr
}

fn read(dir: &Path, name: &str) -> String {
    std::fs::read_to_string(dir.join(name)).unwrap_or_else(|e| panic!("{}: {e}", dir.join(name).display()))
}

#[test]
fn shards_and_threads_do_not_change_the_numbers() {
    let root = tempfile::tempdir().unwrap();
    let whole = root.path().join("whole");
    reproduce(&whole, &[], "2");
    for file in ["fig3.csv", "fig3.svg", "fig3.png", "fig4.csv", "fig4.svg", "fig4.png"] {
        assert!(whole.join(file).exists(), "{file} missing");
    }
    assert!(read(&whole, "fig3.csv").starts_with("method,iteration,mean,stderr,runs\n"));
    assert!(read(&whole, "fig4.csv").starts_with("method,m,mean,stderr,instances\n"));

    let (a, b) = (root.path().join("a"), root.path().join("b"));
    let stderr = reproduce(&a, &["--shard", "0/2"], "1");
    assert!(stderr.contains("the table and plots are written once all are"), "{stderr}");
    assert!(!a.join("fig3.csv").exists(), "a shard writes no table");
    reproduce(&b, &["--shard", "1/2"], "1");
    let merged = root.path().join("merged");
    std::fs::create_dir_all(&merged).unwrap();
    std::fs::write(merged.join("runs.jsonl"), read(&a, "runs.jsonl") + &read(&b, "runs.jsonl")).unwrap();
    let stderr = reproduce(&merged, &[], "1");
    assert!(stderr.contains("fig3: reusing 4 finished runs"), "{stderr}");
    assert!(stderr.contains("fig4: reusing 3 finished runs"), "{stderr}");
    assert!(!stderr.contains("runs to do"), "the merge computes nothing: {stderr}");
    assert_eq!(read(&merged, "fig3.csv"), read(&whole, "fig3.csv"));
    assert_eq!(read(&merged, "fig4.csv"), read(&whole, "fig4.csv"));
}
