//! The docs stay true: ARCHITECTURE.md names only paths that exist, the README's test command
//! is what CI runs, and the README's scenario reference covers every field.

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

/// The `[dependencies]` names of a workspace member's manifest.
fn dependencies(manifest: &str) -> Vec<String> {
    let text = read(manifest);
    let table: toml::Table = text.parse().unwrap_or_else(|e| panic!("{manifest}: {e}"));
    table.get("dependencies").and_then(|d| d.as_table()).map(|d| d.keys().cloned().collect()).unwrap_or_default()
}

#[test]
fn robots_cannot_reach_the_flow_model_and_only_cellbus_uses_iceoryx2() {
    // The agent links the protocol and the cell map, never `world` (the flow model); nor does
    // anything the agent depends on.
    for manifest in ["agent/Cargo.toml", "cellbus/Cargo.toml", "world/map/Cargo.toml"] {
        assert!(!dependencies(manifest).iter().any(|d| d == "world"), "{manifest} depends on world");
    }
    for manifest in ["agent/Cargo.toml", "world/Cargo.toml", "world/map/Cargo.toml", "harness/Cargo.toml", "tests/Cargo.toml"] {
        assert!(!dependencies(manifest).iter().any(|d| d == "iceoryx2"), "{manifest} uses iceoryx2 directly");
    }
    assert!(dependencies("cellbus/Cargo.toml").iter().any(|d| d == "iceoryx2"));
}
