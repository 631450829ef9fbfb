//! Bad input gets a clear error naming the file, the key and the fix, exit code 1, and no
//! panic; nothing is run and no output directory is made.

use std::time::Duration;

use gyreswarm_tests::{Sandbox, code, stderr};

fn fails_with(sb: &Sandbox, args: &[&str], needles: &[&str]) {
    let out = sb.run(sb.harness().args(args), Duration::from_secs(60));
    let err = stderr(&out);
    assert_eq!(code(&out.status), Some(1), "args {args:?}: stderr {err}");
    assert!(!err.contains("panicked"), "args {args:?} panicked: {err}");
    for n in needles {
        assert!(err.contains(n), "args {args:?}: `{n}` missing from: {err}");
    }
}

#[test]
fn an_unknown_key_in_a_scenario_file_names_the_file_and_the_key() {
    let sb = Sandbox::new();
    std::fs::write(sb.path().join("bad.toml"), "robots = 10\n[controller]\nT_cc = 5\n").expect("write");
    fails_with(&sb, &["run", "--in-process", "bad.toml", "--out", "r"], &["bad.toml", "controller", "T_cc", "expected one of"]);
    assert!(!sb.path().join("r").exists());
}

#[test]
fn invalid_toml_names_the_file_and_the_line() {
    let sb = Sandbox::new();
    std::fs::write(sb.path().join("broken.toml"), "robots = 10\nt_end = = 3\n").expect("write");
    fails_with(&sb, &["run", "--in-process", "broken.toml"], &["broken.toml", "not valid TOML", "line 2"]);
}

#[test]
fn a_wrong_type_names_the_key() {
    let sb = Sandbox::new();
    std::fs::write(sb.path().join("typed.toml"), "robots = \"many\"\n").expect("write");
    fails_with(&sb, &["run", "--in-process", "typed.toml"], &["typed.toml", "`robots`", "invalid type"]);
}

#[test]
fn t_c_beyond_t_a_is_refused_with_the_allowed_range() {
    let sb = Sandbox::new();
    fails_with(&sb, &["run", "--in-process", "--set", "controller.T_c=12"], &["controller.T_c", "[0, controller.T_a = 10]"]);
}

#[test]
fn non_positive_steps_are_refused() {
    let sb = Sandbox::new();
    fails_with(&sb, &["run", "--in-process", "--set", "physics.dt_s=-0.1"], &["physics.dt_s", "> 0"]);
    fails_with(&sb, &["run", "--in-process", "--set", "physics.substeps=0"], &["physics.substeps", "at least 1"]);
}

#[test]
fn counts_that_do_not_match_the_swarm_are_refused() {
    let sb = Sandbox::new();
    let counts = format!("desired=[{}]", vec!["10"; 16].join(","));
    fails_with(&sb, &["run", "--in-process", "--robots", "100", "--set", &counts], &["desired", "sum to 160", "100 robots"]);
}

#[test]
fn a_missing_scenario_lists_the_builtins() {
    let sb = Sandbox::new();
    fails_with(&sb, &["run", "--in-process", "no-such.toml"], &["no-such.toml", "ring, block, l-shape, passive"]);
}

#[test]
fn bad_fault_schedules_name_the_fault_the_field_and_the_fix() {
    let sb = Sandbox::new();
    let run = |fault: &str| vec!["run".to_string(), "--in-process".into(), "--robots".into(), "50".into(), "--fault".into(), fault.into()];
    let cases: [(&str, &[&str]); 8] = [
        ("kill", &["--fault `kill`", "KIND:at=TIME", "kill:at=20:fraction=0.2"]),
        ("kill:at=20", &["fault[0].robots/fraction/cell", "exactly one of"]),
        ("boom:at=20:robots=1", &["fault[0].kind", "unknown variant `boom`"]),
        ("kill:at=9999:robots=1", &["fault[0].at", "t_end = 450"]),
        ("kill:at=20:robots=50", &["fault[0].robots", "0 to 49"]),
        ("kill:at=20:fraction=2", &["fault[0].fraction", "(0, 1]"]),
        ("stall:at=20:robots=1", &["fault[0].for", "needs its duration"]),
        ("kill:at=20:robots=1:speed=3", &["fault[0]", "unknown field `speed`"]),
    ];
    for (fault, needles) in cases {
        let args = run(fault);
        fails_with(&sb, &args.iter().map(String::as_str).collect::<Vec<_>>(), needles);
    }
    std::fs::write(sb.path().join("f.toml"), "[[fault]]\nkind = \"kill\"\nat = 5.0\ncell = 99\n").expect("write");
    fails_with(&sb, &["run", "--in-process", "f.toml"], &["f.toml", "fault[0].cell", "0 to 15"]);
}

#[test]
fn bad_command_line_values_give_a_usage_or_input_error_and_never_a_panic() {
    let sb = Sandbox::new();
    let cases: [&[&str]; 16] = [
        &["run", "--robots", "-1"],
        &["run", "--robots", "x"],
        &["run", "--seed", "-5"],
        &["run", "--deadline-ms", "0"],
        &["run", "--set", "="],
        &["run", "--set", "robots"],
        &["run", "--set", "flow.A.x=1"],
        &["run", "--set", "t_end=nan"],
        &["run", "--fault", ":::"],
        &["run", "--fault", "kill:at=1:robots=,"],
        &["run", "--fault", "kill:at=1e400:robots=1"],
        &["sweep", "no-such.toml"],
        &["plot"],
        &["analyse", "nowhere"],
        &["reproduce", "--jobs", "x"],
        &["clean", "--shm", "/no/such/dir"],
    ];
    for args in cases {
        let out = sb.run(sb.harness().args(args), Duration::from_secs(60));
        let err = stderr(&out);
        assert!(matches!(code(&out.status), Some(1 | 2)), "args {args:?}: exit {:?}, stderr {err}", out.status);
        assert!(!err.contains("panicked") && !err.is_empty(), "args {args:?}: {err}");
    }
}

#[test]
fn a_policy_this_build_does_not_know_is_refused_before_anything_is_written() {
    let sb = Sandbox::new();
    let policy = "controller.policy=\"station-keeping\"";
    let base = ["run", "ring", "--robots", "10", "--set", "t_end=2", "--set", policy, "--quiet", "--no-plot"];
    fails_with(&sb, &[&base[..], &["--in-process", "--out", "ip"]].concat(), &["no policy `station-keeping`", "Your own controller"]);
    fails_with(&sb, &[&base[..], &["--out", "mp"]].concat(), &["policy `station-keeping` is not built in", "--in-process"]);
    assert!(!sb.path().join("ip").exists() && !sb.path().join("mp").exists(), "no run directory is made");
    fails_with(&sb, &["run", "ring", "--set", "controller.policy=\"\"", "--in-process"], &["controller.policy", "needs a name"]);
    // A table's built-in robots with a policy the built-in agent does not know.
    let table = "agent=[{ ids = [1, 2], policy = \"station-keeping\" }]";
    fails_with(
        &sb,
        &["run", "ring", "--robots", "10", "--set", "t_end=2", "--set", table, "--out", "mp2"],
        &["agent[0]", "give the table the `program`"],
    );
    assert!(!sb.path().join("mp2").exists(), "no run directory is made");
}

#[test]
fn agent_tables_that_overlap_or_name_programs_in_process_are_refused_naming_them() {
    let sb = Sandbox::new();
    let base = ["run", "ring", "--robots", "10", "--set", "t_end=2", "--quiet", "--no-plot"];
    let overlap = "agent=[{ ids = [\"0..4\"], policy = \"passive\" }, { fraction = 0.5 }]";
    fails_with(&sb, &[&base[..], &["--set", overlap, "--in-process"]].concat(), &["agent[1]", "robot 1", "agent[0]", "disjoint"]);
    let external = "agent=[{ program = \"my-agent --fast\", ids = [3] }]";
    fails_with(
        &sb,
        &[&base[..], &["--set", external, "--in-process", "--out", "ip"]].concat(),
        &["agent[0]", "my-agent", "without --in-process"],
    );
    assert!(!sb.path().join("ip").exists(), "no run directory is made");
    fails_with(&sb, &[&base[..], &["--set", "agent=[{ cells = [] }]"]].concat(), &["agent[0].cells", "at least one cell"]);
    fails_with(&sb, &[&base[..], &["--set", "agent=[{ ids = [\"5..2\"] }]"]].concat(), &["agent[0].ids", "\"A..B\""]);
}
