//! Architecture invariants that cannot rot (ARCHITECTURE.md): each crate's normal
//! dependencies point down the layer table only, and clarabel stays inside `irl`.

use std::collections::BTreeMap;

/// Workspace crates each crate may depend on (normal dependencies).
const ALLOWED: &[(&str, &[&str])] = &[
    ("mdp-core", &[]),
    ("solvers", &["mdp-core"]),
    ("irl", &["mdp-core", "solvers"]),
    ("envs-gridworld", &["mdp-core"]),
    ("envs-highway", &["mdp-core"]),
    ("experiments", &["mdp-core", "solvers", "irl", "envs-gridworld", "envs-highway"]),
];

/// The names under `[dependencies]` of a Cargo.toml (not dev or build ones).
fn normal_dependencies(manifest: &str) -> Vec<String> {
    let mut names = Vec::new();
    let mut inside = false;
    for line in manifest.lines() {
        let line = line.trim();
        if line.starts_with('[') {
            inside = line == "[dependencies]";
            continue;
        }
        if inside && !line.is_empty() && !line.starts_with('#') {
            let name = line.split(['=', '.', ' ']).next().unwrap_or_default();
            names.push(name.trim().to_owned());
        }
    }
    names
}

#[test]
fn crates_depend_only_downwards() {
    let root = env!("CARGO_MANIFEST_DIR");
    let allowed: BTreeMap<&str, &[&str]> = ALLOWED.iter().copied().collect();
    let workspace: Vec<&str> = allowed.keys().copied().collect();
    let mut seen = 0;
    for entry in std::fs::read_dir(format!("{root}/crates")).unwrap() {
        let dir = entry.unwrap().path();
        let name = dir.file_name().unwrap().to_str().unwrap().to_owned();
        let manifest = std::fs::read_to_string(dir.join("Cargo.toml")).unwrap();
        let Some(ok) = allowed.get(name.as_str()) else {
            panic!("crates/{name} is not in the layer table of tests/tidy.rs and ARCHITECTURE.md");
        };
        for dep in normal_dependencies(&manifest) {
            if workspace.contains(&dep.as_str()) {
                assert!(ok.contains(&dep.as_str()), "crates/{name} depends on {dep}, which is not below it");
            }
            if dep == "clarabel" {
                assert_eq!(name, "irl", "crates/{name} uses clarabel: keep the QP solver inside irl");
            }
        }
        seen += 1;
    }
    assert!(seen >= 4, "found only {seen} crates");
}

#[test]
fn the_parser_reads_dependency_sections() {
    let deps = normal_dependencies(
        "[package]\nname = \"x\"\n[dependencies]\na.workspace = true\nb = \"1\"\n[dev-dependencies]\nc = \"1\"\n",
    );
    assert_eq!(deps, ["a", "b"]);
}
