//! `harness sweep`: a resumed sweep equals an uninterrupted one; bad sweep files are refused
//! with the file, key and fix named.

use std::time::Duration;

use gyreswarm_tests::{Sandbox, code, stderr, stdout};

const DEADLINE: Duration = Duration::from_secs(240);

const SWEEP: &str = r#"
name = "tc"
base = "ring"
seeds = 2
[set]
robots = 30
t_end = 20
[grid]
"controller.T_c" = [2, 8]
desired = ["ring", "block"]
"#;

fn sweep(sb: &Sandbox, file: &str, out: &str) -> std::process::Output {
    sb.run(sb.harness().args(["sweep", file, "--out", out, "--quiet"]), DEADLINE)
}

#[test]
fn a_resumed_sweep_equals_an_uninterrupted_one() {
    let sb = Sandbox::new();
    std::fs::write(sb.path().join("tc.toml"), SWEEP).expect("write");
    let whole = sweep(&sb, "tc.toml", "a");
    assert_eq!(code(&whole.status), Some(0), "stderr: {}", stderr(&whole));
    assert!(stdout(&whole).contains("8 run, 0 already done, 0 failed"), "{}", stdout(&whole));
    assert_eq!(sb.read("a/sweep.csv").lines().count(), 1 + 8);
    assert_eq!(sb.read("a/aggregate.csv").lines().count(), 1 + 4);

    // The same sweep, cut short: one run never happened, one was stopped halfway.
    let first = sweep(&sb, "tc.toml", "b");
    assert_eq!(code(&first.status), Some(0), "stderr: {}", stderr(&first));
    std::fs::remove_dir_all(sb.path().join("b/p003-s2")).expect("remove a run");
    let summary = sb.path().join("b/p001-s1/summary.json");
    let text = std::fs::read_to_string(&summary).expect("summary").replace("\"completed\"", "\"running\"");
    std::fs::write(&summary, text).expect("write");
    let resumed = sweep(&sb, "tc.toml", "b");
    assert_eq!(code(&resumed.status), Some(0), "stderr: {}", stderr(&resumed));
    assert!(stdout(&resumed).contains("2 run, 6 already done, 0 failed"), "{}", stdout(&resumed));
    assert_eq!(sb.read("a/sweep.csv"), sb.read("b/sweep.csv"));
    assert_eq!(sb.read("a/aggregate.csv"), sb.read("b/aggregate.csv"));
    assert_eq!(sb.read("a/p001-s1/population.csv"), sb.read("b/p001-s1/population.csv"));

    // Nothing left to do: a third call runs nothing.
    let again = sweep(&sb, "tc.toml", "b");
    assert!(stdout(&again).contains("0 run, 8 already done"), "{}", stdout(&again));
}

#[test]
fn a_dry_run_prints_the_plan_and_runs_nothing() {
    let sb = Sandbox::new();
    std::fs::write(sb.path().join("tc.toml"), SWEEP).expect("write");
    let out = sb.run(sb.harness().args(["sweep", "tc.toml", "--out", "d", "--dry-run"]), DEADLINE);
    assert_eq!(code(&out.status), Some(0), "stderr: {}", stderr(&out));
    let text = stdout(&out);
    assert!(text.contains("4 points x 2 seeds = 8 runs"), "{text}");
    assert!(text.contains("p003: controller.T_c = 8, desired = \"block\""), "{text}");
    assert!(!sb.path().join("d").exists());
}

#[test]
fn bad_sweep_files_name_the_file_the_key_and_the_fix() {
    let sb = Sandbox::new();
    let cases: [(&str, &[&str]); 4] = [
        ("seeds = 2\n[grids]\nt_end = [1]\n", &["bad.toml", "grids"]),
        ("[grid]\nt_end = 5\n", &["bad.toml", "t_end", "list of values"]),
        ("[grid]\n\"controller.T_c\" = [5, 11]\n", &["bad.toml", "controller.T_c = 11", "controller.T_c", "T_a"]),
        ("seeds = 0\n[grid]\nt_end = [1]\n", &["bad.toml", "seeds"]),
    ];
    for (text, needles) in cases {
        std::fs::write(sb.path().join("bad.toml"), text).expect("write");
        let out = sb.run(sb.harness().args(["sweep", "bad.toml", "--out", "x"]), DEADLINE);
        assert_eq!(code(&out.status), Some(1), "{text}: stderr {}", stderr(&out));
        let err = stderr(&out);
        for n in needles {
            assert!(err.contains(n), "{text}: `{n}` missing from: {err}");
        }
        assert!(!err.contains("panicked"), "{err}");
        assert!(!sb.path().join("x").exists(), "nothing runs for a bad file");
    }
}
