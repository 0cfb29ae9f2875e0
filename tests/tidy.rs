//! Architecture invariants that cannot rot (ARCHITECTURE.md): each crate's normal
//! dependencies point down the layer table only, and clarabel stays inside `irl`.
//!
//! The dependencies come from `cargo metadata`, Cargo's own reading of the manifests,
//! so every way of writing one counts (`[dependencies]`, `[dependencies.foo]`,
//! `[target.'cfg(..)'.dependencies]`, renamed packages).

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

/// Each workspace package under `root/crates/` with the package names of its normal
/// dependencies (not dev or build ones, whatever their target), from `cargo metadata`.
fn normal_dependencies(metadata: &serde_json::Value, root: &str) -> BTreeMap<String, Vec<String>> {
    let crates = format!("{}/crates/", root.replace('\\', "/").trim_end_matches('/'));
    let mut packages = BTreeMap::new();
    for package in metadata["packages"].as_array().expect("cargo metadata lists packages") {
        let manifest = package["manifest_path"].as_str().unwrap().replace('\\', "/");
        if !manifest.starts_with(&crates) {
            continue;
        }
        let deps = package["dependencies"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|d| d["kind"].is_null())
            .map(|d| d["name"].as_str().unwrap().to_owned())
            .collect();
        packages.insert(package["name"].as_str().unwrap().to_owned(), deps);
    }
    packages
}

#[test]
fn crates_depend_only_downwards() {
    let output = std::process::Command::new(env!("CARGO"))
        .args(["metadata", "--format-version", "1", "--no-deps"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("cargo runs");
    assert!(output.status.success(), "cargo metadata: {}", String::from_utf8_lossy(&output.stderr));
    let metadata: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    let allowed: BTreeMap<&str, &[&str]> = ALLOWED.iter().copied().collect();
    let workspace: Vec<&str> = allowed.keys().copied().collect();
    let packages = normal_dependencies(&metadata, env!("CARGO_MANIFEST_DIR"));
    for (name, deps) in &packages {
        let Some(ok) = allowed.get(name.as_str()) else {
            panic!("crates/{name} is not in the layer table of tests/tidy.rs and ARCHITECTURE.md");
        };
        for dep in deps {
            if workspace.contains(&dep.as_str()) {
                assert!(ok.contains(&dep.as_str()), "crates/{name} depends on {dep}, which is not below it");
            }
            if dep == "clarabel" {
                assert_eq!(name, "irl", "crates/{name} uses clarabel: keep the QP solver inside irl");
            }
        }
    }
    assert_eq!(packages.len(), ALLOWED.len(), "the crates under crates/: {:?}", packages.keys());
}

/// The reading counts target-specific and table-form dependencies as normal ones, and
/// dev and build ones not.
#[test]
fn the_reading_keeps_normal_dependencies_only() {
    let metadata = serde_json::json!({"packages": [{
        "name": "solvers",
        "manifest_path": "/w/crates/solvers/Cargo.toml",
        "dependencies": [
            {"name": "mdp-core", "kind": null, "target": null},
            {"name": "irl", "kind": null, "target": "cfg(unix)"},
            {"name": "experiments", "kind": "dev", "target": null},
            {"name": "envs-highway", "kind": "build", "target": null},
        ],
    }, {"name": "xtask", "manifest_path": "/w/xtask/Cargo.toml", "dependencies": []},
        // A checkout whose own path has a `crates` directory: only `root/crates/` counts.
        {"name": "apprentice", "manifest_path": "/crates/w/Cargo.toml", "dependencies": []}]});
    assert!(normal_dependencies(&metadata, "/crates/w").is_empty());
    let packages = normal_dependencies(&metadata, "/w");
    assert_eq!(packages.len(), 1);
    assert_eq!(packages["solvers"], ["mdp-core", "irl"]);
}
