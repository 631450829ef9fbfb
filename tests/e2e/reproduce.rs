//! `harness reproduce --quick`: the whole study at a small size writes a report whose tables
//! carry the paper's Table 1 beside our figures, and every picture it shows exists.

use std::time::Duration;

use gyreswarm_tests::{Sandbox, code, stderr, stdout};

#[test]
fn the_quick_reproduction_writes_a_report_with_every_table_and_picture() {
    let sb = Sandbox::new();
    let out = sb.run(sb.harness().args(["reproduce", "--quick", "--out", "q", "--quiet"]), Duration::from_secs(240));
    assert_eq!(code(&out.status), Some(0), "stderr: {}", stderr(&out));
    assert!(stdout(&out).contains("report in"), "{}", stdout(&out));
    let report = sb.read("q/REPORT.md");
    for needle in [
        "quick version",
        "## Case I",
        "## Case II",
        "| ring | 8 |",
        "3.45",
        "12.99",
        "30.09",
        "4.09",
        "baseline (PID)",
        "passive",
        "## Case III: the tank (SYNTHETIC data)",
        "| T_a (s) |",
        "Passive swarm (no control): final RMSE",
    ] {
        assert!(report.contains(needle), "REPORT.md lacks `{needle}`");
    }
    // Every image the report shows is there and drawn.
    let images: Vec<&str> =
        report.lines().filter_map(|l| l.strip_prefix("![")).filter_map(|l| l.split("](").nth(1)?.strip_suffix(')')).collect();
    assert!(images.len() >= 12, "only {} pictures in the report", images.len());
    for image in images {
        let bytes = std::fs::read(sb.path().join("q").join(image)).unwrap_or_else(|e| panic!("{image}: {e}"));
        assert!(bytes.starts_with(b"\x89PNG") && bytes.len() > 5_000, "{image} is not a drawn PNG");
    }
    // Each sweep is an ordinary sweep file, and running again resumes with nothing to do.
    assert!(sb.read("q/case1-ring.toml").contains("\"controller.T_c\""));
    let again = sb.run(sb.harness().args(["reproduce", "--quick", "--out", "q"]), Duration::from_secs(240));
    assert_eq!(code(&again.status), Some(0), "stderr: {}", stderr(&again));
    assert!(!stderr(&again).contains("sweep `case1-ring` 1/"), "a finished study ran again: {}", stderr(&again));
}

#[test]
fn one_case_alone_gets_a_report_of_its_own() {
    let sb = Sandbox::new();
    let out = sb.run(sb.harness().args(["reproduce", "--quick", "--case", "3", "--out", "t", "--quiet"]), Duration::from_secs(240));
    assert_eq!(code(&out.status), Some(0), "stderr: {}", stderr(&out));
    let report = sb.read("t/REPORT.md");
    assert!(report.starts_with("# Reproduction of Mallory, Hsieh, Forgoston & Schwartz (2013): Case III"), "{report}");
    assert!(!report.contains("## Case I:") && report.contains("## Case III"), "{report}");
    assert!(sb.read("t/case3-ta5.toml").contains("base = \"tank\""));
    assert!(!sb.path().join("t/case1-ring.toml").exists(), "only Case III ran");
    let bad = sb.run(sb.harness().args(["reproduce", "--quick", "--case", "4"]), Duration::from_secs(60));
    assert_eq!(code(&bad.status), Some(2), "{}", stderr(&bad));
}
