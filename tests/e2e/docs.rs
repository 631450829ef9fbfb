//! The docs stay true: ARCHITECTURE.md names only paths that exist, the crate graph is the
//! layering it describes, the README's test command is what CI runs, and the README's
//! scenario reference covers every field.

use std::path::{Path, PathBuf};
use std::time::Duration;

use gyreswarm_tests::{Sandbox, stdout};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("tests/ sits in the workspace").to_path_buf()
}

fn read(rel: &str) -> String {
    std::fs::read_to_string(root().join(rel)).unwrap_or_else(|e| panic!("cannot read {rel}: {e}"))
}

/// Backticked spans of `text`.
fn code_spans(text: &str) -> Vec<&str> {
    text.split('`').skip(1).step_by(2).collect()
}

#[test]
fn every_path_architecture_md_names_exists() {
    let text = read("ARCHITECTURE.md");
    let paths: Vec<&str> = code_spans(&text)
        .into_iter()
        .filter(|s| s.contains('/') && !s.contains(' ') && s.chars().all(|c| c.is_ascii_alphanumeric() || "_./-".contains(c)))
        .collect();
    assert!(paths.len() > 20, "expected ARCHITECTURE.md to name many paths, found {paths:?}");
    let missing: Vec<&&str> = paths.iter().filter(|p| !root().join(p).exists()).collect();
    assert!(missing.is_empty(), "ARCHITECTURE.md names paths that do not exist: {missing:?}");
}

#[test]
fn ci_runs_exactly_the_readme_test_command() {
    let readme = read("README.md");
    let command = readme
        .lines()
        .skip_while(|l| !l.starts_with("# Run the tests"))
        .nth(1)
        .expect("the README has a `# Run the tests:` line followed by the command");
    assert!(command.starts_with("cargo "), "{command}");
    let ci = read(".ci/run");
    assert!(ci.lines().any(|l| l.trim() == command.trim()), ".ci/run does not run the README's test command `{command}`");
}

#[test]
fn the_scenario_reference_covers_every_field() {
    let sb = Sandbox::new();
    let out = sb.run(sb.harness().arg("show"), Duration::from_secs(60));
    let readme = read("README.md");
    let mut table = String::new();
    for line in stdout(&out).lines() {
        let line = line.trim();
        if let Some(name) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            table = format!("{name}.");
        } else if let Some((key, _)) = line.split_once(" = ") {
            let key = format!("{table}{key}");
            assert!(readme.contains(&format!("`{key}`")), "the README's scenario reference lacks `{key}`");
        }
    }
}

/// The workspace's crates and, for each, the workspace crates and the external ones it
/// depends on directly (normal and build dependencies; dev-dependencies aside), from `cargo
/// metadata`.
fn crate_graph() -> std::collections::BTreeMap<String, Vec<String>> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = std::process::Command::new(cargo)
        .args(["metadata", "--format-version", "1", "--no-deps", "--offline"])
        .current_dir(root())
        .output()
        .expect("cargo metadata runs");
    assert!(out.status.success(), "cargo metadata failed: {}", String::from_utf8_lossy(&out.stderr));
    let meta: serde_json::Value = serde_json::from_slice(&out.stdout).expect("cargo metadata prints JSON");
    let mut graph = std::collections::BTreeMap::new();
    for package in meta["packages"].as_array().expect("packages") {
        let deps = package["dependencies"]
            .as_array()
            .expect("dependencies")
            .iter()
            .filter(|d| d["kind"].as_str() != Some("dev"))
            .map(|d| d["name"].as_str().expect("name").to_string())
            .collect();
        graph.insert(package["name"].as_str().expect("name").to_string(), deps);
    }
    graph
}

/// The layers, bottom first: a crate may depend only on crates of lower layers.
const LAYERS: &[&[&str]] = &[
    &["cellmap", "gang"],
    &["protocol"],
    &["cellbus"],
    &["world", "agent", "hosts"],
    &["flowdata"],
    &["scenario"],
    &["world-process"],
    &["harness"],
    &["gyreswarm-tests", "station-keeping"],
];

#[test]
fn the_crates_are_layered_top_to_bottom_and_only_cellbus_uses_iceoryx2() {
    let graph = crate_graph();
    let layer = |name: &str| LAYERS.iter().position(|l| l.contains(&name));
    for (name, deps) in &graph {
        let own = layer(name).unwrap_or_else(|| panic!("crate `{name}` has no place in LAYERS (tests/e2e/docs.rs): give it one"));
        for dep in deps.iter().filter(|d| graph.contains_key(*d)) {
            let theirs = layer(dep).expect("every workspace crate has a layer");
            assert!(theirs < own, "`{name}` depends on `{dep}`, which is not below it");
        }
        assert!(name == "cellbus" || !deps.iter().any(|d| d == "iceoryx2"), "`{name}` uses iceoryx2 directly; only cellbus may");
        assert!(name == "hosts" || !deps.iter().any(|d| d == "zenoh"), "`{name}` uses Zenoh directly; only hosts may");
    }
    assert!(graph["cellbus"].iter().any(|d| d == "iceoryx2"));
    // The robots never reach the flow model, and the world knows no robot code: nothing below
    // either depends on the other, transitively.
    let reaches = |from: &str, to: &str| {
        let mut seen = vec![from.to_string()];
        let mut i = 0;
        while i < seen.len() {
            for d in graph.get(&seen[i]).into_iter().flatten() {
                if graph.contains_key(d) && !seen.contains(d) {
                    seen.push(d.clone());
                }
            }
            i += 1;
        }
        seen.iter().any(|s| s == to)
    };
    assert!(!reaches("agent", "world"), "agent reaches world");
    assert!(!reaches("world", "agent"), "world reaches agent");
    // The pure core and the readers of records compile no iceoryx2 at all.
    for pure in ["world", "flowdata", "protocol"] {
        assert!(!reaches(pure, "cellbus"), "`{pure}` reaches cellbus, and with it iceoryx2");
    }
}
