//! `cargo xtask prop [--cases N]`: the property-based checks of the paper's bounds
//! (docs/verification.md) at a larger case count than `cargo test` uses.
//!
//! Each property is one `#[test]` named as the property in a `properties` test target
//! (`tests/properties_loaders.rs` at the root). This runs them one at a time with
//! `cargo test --release -p <package> --test <target> <name> -- --exact`, with
//! `PROPTEST_CASES` set to the case count and `PROPTEST_RNG_SEED` to one seed for the
//! whole run (the given one if that variable is set, else a fresh one), prints one line
//! per property and `N passed, M failed` at the end. A failure prints proptest's shrunk
//! case and the command that replays it.

use std::collections::hash_map::RandomState;
use std::hash::{BuildHasher, Hasher};
use std::process::Command;
use std::time::Instant;

/// One property: its name (and test function), where it lives, and its default case
/// count here (each `cargo test` default is in its test file).
struct Property {
    name: &'static str,
    package: &'static str,
    target: &'static str,
    cases: u32,
}

/// The properties, in the order of the issue. The counts make the whole run take about
/// two minutes on two cores after the build.
const PROPERTIES: &[Property] = &[
    Property { name: "theorem1", package: "irl", target: "properties", cases: 10000 },
    Property { name: "lemma3", package: "irl", target: "properties", cases: 10000 },
    Property { name: "eq13", package: "irl", target: "properties", cases: 10000 },
    Property { name: "theorem2", package: "irl", target: "properties", cases: 4000 },
    Property { name: "mixture", package: "mdp-core", target: "properties", cases: 4000 },
    Property { name: "caratheodory", package: "irl", target: "properties", cases: 10000 },
    Property { name: "degradation", package: "irl", target: "properties", cases: 10000 },
    Property { name: "planners", package: "solvers", target: "properties", cases: 50000 },
    Property { name: "loaders", package: "apprentice", target: "properties_loaders", cases: 50000 },
];

/// Runs every property with `cases` cases each (or its default), and reports.
pub fn run(cases: Option<u32>) -> Result<(), String> {
    let cargo = crate::cargo();
    let root = crate::workspace_root();
    let seed = match std::env::var("PROPTEST_RNG_SEED") {
        Ok(v) => v.trim().parse::<u64>().map_err(|_| format!("PROPTEST_RNG_SEED={v} is not a u64"))?,
        Err(_) => RandomState::new().build_hasher().finish(),
    };
    let cargo_test = |p: &Property| {
        let mut command = Command::new(&cargo);
        command.current_dir(&root).args(["test", "--release", "-p", p.package, "--test", p.target]);
        command
    };

    // Build every test target first, so that the times below are the properties' own.
    let mut built: Vec<(&str, &str)> = Vec::new();
    for p in PROPERTIES {
        if built.contains(&(p.package, p.target)) {
            continue;
        }
        built.push((p.package, p.target));
        let out = cargo_test(p).arg("--no-run").output().map_err(|e| format!("running cargo: {e}"))?;
        if !out.status.success() {
            eprintln!("{}", String::from_utf8_lossy(&out.stderr));
            return Err(format!("building the {} tests of {} failed", p.target, p.package));
        }
    }
    println!("seed {seed} (PROPTEST_RNG_SEED)");

    let (mut passed, mut failed) = (0, 0);
    let start = Instant::now();
    for p in PROPERTIES {
        let n = cases.unwrap_or(p.cases);
        let began = Instant::now();
        let out = cargo_test(p)
            .args([p.name, "--", "--exact"])
            .env("PROPTEST_CASES", n.to_string())
            .env("PROPTEST_RNG_SEED", seed.to_string())
            .output()
            .map_err(|e| format!("running cargo: {e}"))?;
        let secs = began.elapsed().as_secs_f64();
        let stdout = String::from_utf8_lossy(&out.stdout);
        let stderr = String::from_utf8_lossy(&out.stderr);
        let ok_line = format!("test {} ... ok", p.name);
        if out.status.success() && stdout.lines().any(|l| l.trim() == ok_line) {
            passed += 1;
            println!("{}: {n} cases passed ({secs:.1} s)", p.name);
            continue;
        }
        failed += 1;
        println!("{}: FAILED ({secs:.1} s)", p.name);
        if out.status.success() {
            println!("  no test named {} ran in the {} tests of {}", p.name, p.target, p.package);
        } else {
            for line in failure_excerpt(&stdout, &stderr) {
                println!("  {line}");
            }
        }
        println!(
            "  replay: PROPTEST_RNG_SEED={seed} PROPTEST_CASES={n} cargo test --release -p {} --test {} {} -- --exact",
            p.package, p.target, p.name
        );
    }
    println!("all properties: {:.1} s", start.elapsed().as_secs_f64());
    println!("{passed} passed, {failed} failed");
    if failed == 0 { Ok(()) } else { Err(format!("{failed} of {} properties failed", PROPERTIES.len())) }
}

/// proptest's report of a failure: from `Test failed` (the assertion's message) through
/// the shrunk case to its `successes` count; otherwise (a crash rather than a failed
/// case) the last lines of the output.
fn failure_excerpt(stdout: &str, stderr: &str) -> Vec<String> {
    const MAX_LINES: usize = 400;
    let lines: Vec<&str> = stdout.lines().chain(stderr.lines()).collect();
    if let Some(start) = lines.iter().position(|l| l.contains("Test failed:")) {
        let mut excerpt: Vec<String> = Vec::new();
        for line in &lines[start..] {
            excerpt.push((*line).to_owned());
            if line.trim_start().starts_with("successes:") || excerpt.len() == MAX_LINES {
                break;
            }
        }
        return excerpt;
    }
    let tail = lines.len().saturating_sub(30);
    lines[tail..].iter().map(|l| (*l).to_owned()).collect()
}
