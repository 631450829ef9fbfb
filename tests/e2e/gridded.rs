//! Gridded flows: the synthetic tank record written as PIV files, a run on the files, and the
//! errors bad records get.

use std::time::Duration;

use gyreswarm_tests::{Sandbox, code, stderr, stdout};

const DEADLINE: Duration = Duration::from_secs(120);

/// A short in-process tank run of 60 robots, with `extra` arguments.
fn tank_run(sb: &Sandbox, scenario: &str, out: &str, extra: &[&str]) -> std::process::Output {
    let args = [
        &["run", scenario, "--in-process", "--quiet", "--no-plot", "--robots", "60", "--set", "t_end=12"][..],
        &["--set", "desired=[0,60]", "--out", out],
        extra,
    ]
    .concat();
    sb.run(sb.harness().args(args), DEADLINE)
}

#[test]
fn the_synthetic_tank_written_as_piv_files_runs_exactly_like_the_built_in_record() {
    let sb = Sandbox::new();
    let out = sb.run(sb.harness().args(["flow", "synth-tank", "rec", "--duration", "6", "--nodes", "13", "--seed", "3"]), DEADLINE);
    assert_eq!(code(&out.status), Some(0), "stderr: {}", stderr(&out));
    assert!(stdout(&out).contains("SYNTHETIC"), "{}", stdout(&out));
    let about = sb.json("rec/tank.json");
    assert_eq!(about["synthetic"], true);
    assert_eq!(about["params"]["nodes"], 13);
    let manifest = sb.read("rec/frames.csv");
    assert_eq!(manifest.lines().filter(|l| !l.starts_with('#')).count(), 1 + 45, "a header and 7.5 Hz for 6 s");
    let frame = sb.read("rec/frame_0000.txt");
    assert_eq!(frame.lines().filter(|l| !l.starts_with('#')).count(), 13 * 13);
    assert!(sb.read("rec/README.txt").starts_with("SYNTHETIC DATA"));
    // Writing again over the record is refused.
    let again = sb.run(sb.harness().args(["flow", "synth-tank", "rec"]), DEADLINE);
    assert_eq!(code(&again.status), Some(1));
    assert!(stderr(&again).contains("already holds a record"), "{}", stderr(&again));

    // The files, read by the PIV reader, give the same run as the record made in memory.
    let files = tank_run(&sb, "rec/tank.toml", "files", &[]);
    assert_eq!(code(&files.status), Some(0), "stderr: {}", stderr(&files));
    let memory = tank_run(
        &sb,
        "tank",
        "memory",
        &["--set", "flow.data.tank.nodes=13", "--set", "flow.data.tank.duration_s=6", "--set", "flow.data.tank.seed=3"],
    );
    assert_eq!(code(&memory.status), Some(0), "stderr: {}", stderr(&memory));
    assert_eq!(sb.read("files/population.csv"), sb.read("memory/population.csv"));
    assert_eq!(sb.read("files/positions_final.csv"), sb.read("memory/positions_final.csv"));
    // The run directory's scenario names the files by absolute path and the workspace.
    let resolved = sb.read("files/scenario.toml");
    assert!(resolved.contains("workspace = [0.0, 0.0, 0.6, 0.6]"), "{resolved}");
    let frames_line = resolved.lines().find(|l| l.starts_with("frames = ")).expect("frames");
    assert!(frames_line.contains(&sb.path().canonicalize().expect("path").display().to_string()), "{frames_line}");
}

/// The scenario without its `[flow.data]` table.
fn without_data(scenario: &str) -> String {
    let (head, rest) = scenario.split_once("[flow.data]").expect("a data table");
    let (_, tail) = rest.split_once("[noise]").expect("a noise table");
    format!("{head}[noise]{tail}")
}

#[test]
fn bad_records_are_refused_naming_the_file_or_field() {
    let sb = Sandbox::new();
    let out = sb.run(sb.harness().args(["flow", "synth-tank", "rec", "--duration", "2", "--nodes", "5"]), DEADLINE);
    assert_eq!(code(&out.status), Some(0), "stderr: {}", stderr(&out));
    let scenario = sb.read("rec/tank.toml");
    let cases: [(&str, String, &[&str]); 5] = [
        ("missing.toml", scenario.replace("frames.csv", "nowhere.csv"), &["nowhere.csv"]),
        ("glob.toml", scenario.replace("frames.csv", "frame_*.txt"), &["flow.data.frame_dt"]),
        ("shape.toml", scenario.clone(), &["frame_0003.txt", "same full grid"]),
        (
            "outside.toml",
            scenario.replace("after = \"loop\"", "after = \"loop\"\nworkspace = [0.0, 0.0, 0.7, 0.6]"),
            &["flow.data.workspace", "inside the record's extent"],
        ),
        ("nodata.toml", without_data(&scenario), &["flow.kind", "[flow.data]"]),
    ];
    // One frame loses a node: the frames no longer match.
    let frame = sb.read("rec/frame_0003.txt");
    let cut: String = frame.lines().take(frame.lines().count() - 1).map(|l| format!("{l}\n")).collect();
    for (name, text, expect) in &cases {
        let dir = sb.path().join("rec");
        if *name == "shape.toml" {
            std::fs::write(dir.join("frame_0003.txt"), &cut).expect("cut frame");
        }
        std::fs::write(dir.join(name), text).expect("scenario");
        let out = sb.run(sb.harness().args(["run", &format!("rec/{name}"), "--in-process", "--no-plot", "--out", name]), DEADLINE);
        assert_eq!(code(&out.status), Some(1), "{name}: stderr: {}", stderr(&out));
        for e in *expect {
            assert!(stderr(&out).contains(e), "{name}: `{e}` missing from: {}", stderr(&out));
        }
        assert!(!stderr(&out).contains("panicked"), "{name}: {}", stderr(&out));
        if *name == "shape.toml" {
            std::fs::write(dir.join("frame_0003.txt"), &frame).expect("restore frame");
        }
    }
}

#[test]
fn workspace_cells_must_be_distinct_cells_of_the_grid() {
    let sb = Sandbox::new();
    for bad in ["[4,4]", "[12]", "[]"] {
        let out = sb.run(sb.harness().args(["show", "tank", "--set", &format!("flow.cells={bad}")]), DEADLINE);
        assert_eq!(code(&out.status), Some(1), "{bad}: {}", stderr(&out));
        assert!(stderr(&out).contains("flow.cells") && stderr(&out).contains("3 x 4 grid"), "{bad}: {}", stderr(&out));
    }
    let ok = sb.run(sb.harness().args(["show", "tank"]), DEADLINE);
    assert!(stdout(&ok).contains("cells = [4, 7]"), "{}", stdout(&ok));
}
