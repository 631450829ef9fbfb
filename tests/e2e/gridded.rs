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

/// A file of the shipped samples (`tests/data/`, SYNTHETIC; its README.txt says how each was made).
fn sample(rel: &str) -> String {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data").join(rel).display().to_string()
}

/// The built-in `tank` on a recorded file instead of the record made in memory.
fn on_file(format: &str, file: &str) -> Vec<String> {
    ["--set", &format!("flow.data.format={format}"), "--set", &format!("flow.data.frames={file}")].map(String::from).to_vec()
}

/// The built-in `tank` with the record made in memory from these parameters.
fn in_memory(nodes: u32, duration_s: f64, seed: u64) -> Vec<String> {
    [format!("flow.data.tank.nodes={nodes}"), format!("flow.data.tank.duration_s={duration_s}"), format!("flow.data.tank.seed={seed}")]
        .into_iter()
        .flat_map(|s| ["--set".to_string(), s])
        .collect()
}

fn strs(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

#[test]
fn the_shipped_piv_sample_runs_exactly_like_the_record_it_was_made_from() {
    let sb = Sandbox::new();
    let files = tank_run(&sb, "tank", "files", &strs(&on_file("piv", &sample("piv-small/frames.csv"))));
    assert_eq!(code(&files.status), Some(0), "stderr: {}", stderr(&files));
    let memory = tank_run(&sb, "tank", "memory", &strs(&in_memory(9, 0.4, 4)));
    assert_eq!(code(&memory.status), Some(0), "stderr: {}", stderr(&memory));
    assert_eq!(sb.read("files/population.csv"), sb.read("memory/population.csv"));
    assert_eq!(sb.read("files/positions_final.csv"), sb.read("memory/positions_final.csv"));
    assert!(std::fs::read_to_string(sample("piv-small/README.txt")).expect("readme").starts_with("SYNTHETIC DATA"));
}

#[cfg(not(feature = "netcdf"))]
#[test]
fn a_build_without_netcdf_refuses_netcdf_saying_how_to_get_it() {
    let sb = Sandbox::new();
    let run = tank_run(&sb, "tank", "nc", &strs(&on_file("netcdf", &sample("tank-small.nc"))));
    assert_eq!(code(&run.status), Some(1), "stderr: {}", stderr(&run));
    let write = sb.run(sb.harness().args(["flow", "synth-tank", "rec", "--format", "netcdf"]), DEADLINE);
    assert_eq!(code(&write.status), Some(1), "stderr: {}", stderr(&write));
    for out in [&run, &write] {
        for needle in ["no NetCDF support", "libnetcdf-dev", "--features netcdf"] {
            assert!(stderr(out).contains(needle), "`{needle}` missing from: {}", stderr(out));
        }
        assert!(!stderr(out).contains("panicked"), "{}", stderr(out));
    }
    assert!(!sb.path().join("rec/tank.toml").exists(), "nothing is written");
}

#[cfg(feature = "netcdf")]
#[test]
fn the_synthetic_tank_written_as_netcdf_runs_exactly_like_the_built_in_record() {
    let sb = Sandbox::new();
    let args = ["flow", "synth-tank", "rec", "--format", "netcdf", "--duration", "6", "--nodes", "13", "--seed", "3"];
    let out = sb.run(sb.harness().args(args), DEADLINE);
    assert_eq!(code(&out.status), Some(0), "stderr: {}", stderr(&out));
    assert!(stdout(&out).contains("SYNTHETIC") && stdout(&out).contains("tank.nc"), "{}", stdout(&out));
    assert!(sb.read("rec/tank.toml").contains("format = \"netcdf\""));
    let again = sb.run(sb.harness().args(["flow", "synth-tank", "rec", "--format", "netcdf"]), DEADLINE);
    assert_eq!(code(&again.status), Some(1));
    assert!(stderr(&again).contains("already holds a record"), "{}", stderr(&again));

    let files = tank_run(&sb, "rec/tank.toml", "files", &[]);
    assert_eq!(code(&files.status), Some(0), "stderr: {}", stderr(&files));
    let memory = tank_run(&sb, "tank", "memory", &strs(&in_memory(13, 6.0, 3)));
    assert_eq!(code(&memory.status), Some(0), "stderr: {}", stderr(&memory));
    assert_eq!(sb.read("files/population.csv"), sb.read("memory/population.csv"));
    assert_eq!(sb.read("files/positions_final.csv"), sb.read("memory/positions_final.csv"));

    // The shipped sample too.
    let shipped = tank_run(&sb, "tank", "shipped", &strs(&on_file("netcdf", &sample("tank-small.nc"))));
    assert_eq!(code(&shipped.status), Some(0), "stderr: {}", stderr(&shipped));
    let memory = tank_run(&sb, "tank", "shipped-memory", &strs(&in_memory(9, 2.0, 4)));
    assert_eq!(code(&memory.status), Some(0), "stderr: {}", stderr(&memory));
    assert_eq!(sb.read("shipped/positions_final.csv"), sb.read("shipped-memory/positions_final.csv"));
}

#[cfg(feature = "netcdf")]
#[test]
fn bad_netcdf_records_are_refused_naming_the_file_and_the_field() {
    let sb = Sandbox::new();
    std::fs::write(sb.path().join("text.nc"), "not netcdf").expect("write");
    let text = sb.path().join("text.nc").display().to_string();
    let cases: [(Vec<String>, &[&str]); 3] = [
        (on_file("netcdf", "/nowhere/tank.nc"), &["/nowhere/tank.nc", "cannot open"]),
        (on_file("netcdf", &text), &["text.nc", "NetCDF file"]),
        (
            [on_file("netcdf", &sample("tank-small.nc")), vec!["--set".into(), "flow.data.length_scale=2".into()]].concat(),
            &["flow.data.length_scale", "PIV text"],
        ),
    ];
    for (k, (extra, expect)) in cases.iter().enumerate() {
        let out = tank_run(&sb, "tank", &format!("bad{k}"), &strs(extra));
        assert_eq!(code(&out.status), Some(1), "case {k}: stderr: {}", stderr(&out));
        for e in *expect {
            assert!(stderr(&out).contains(e), "case {k}: `{e}` missing from: {}", stderr(&out));
        }
        assert!(!stderr(&out).contains("panicked"), "case {k}: {}", stderr(&out));
    }
}

#[test]
fn the_ftle_of_a_records_temporal_mean_is_drawn_and_an_analytic_flow_has_none() {
    let sb = Sandbox::new();
    let out = sb.run(sb.harness().args(["ftle", "tank", "--mean", "--grid", "21,21", "--horizon", "5", "--out", "f"]), DEADLINE);
    assert_eq!(code(&out.status), Some(0), "stderr: {}", stderr(&out));
    let meta = sb.json("f/ftle.json");
    assert_eq!((meta["grid"]["nx"].as_u64(), meta["grid"]["x1"].as_f64()), (Some(21), Some(0.6)), "{meta}");
    assert!(sb.path().join("f/ftle.png").exists());
    let bad = sb.run(sb.harness().args(["ftle", "ring", "--mean", "--out", "g"]), DEADLINE);
    assert_eq!(code(&bad.status), Some(1), "{}", stderr(&bad));
    assert!(stderr(&bad).contains("--mean") && stderr(&bad).contains("not a gridded flow"), "{}", stderr(&bad));
}

/// An ocean product's kind of netCDF-4 file: longitude and latitude (latitudes north to south),
/// hours since a date, two depth levels with the surface second, u and v packed as shorts with
/// a fill value at one node.
#[cfg(feature = "netcdf")]
fn ocean_file(path: &std::path::Path) {
    let (nt, nz, ny, nx) = (3, 2, 7, 9);
    let mut f = netcdf::create(path).expect("create");
    for (d, n) in [("time", nt), ("depth", nz), ("lat", ny), ("lon", nx)] {
        f.add_dimension(d, n).expect("dimension");
    }
    let coordinate = |f: &mut netcdf::FileMut, name: &str, attributes: &[(&str, &str)], values: Vec<f64>| {
        let mut var = f.add_variable::<f64>(name, &[name]).expect("coordinate");
        for (k, v) in attributes {
            var.put_attribute(k, *v).expect("attribute");
        }
        var.put_values(&values, ..).expect("values");
    };
    coordinate(&mut f, "time", &[("standard_name", "time"), ("units", "hours since 2024-01-01 00:00:00")], vec![0.0, 1.0, 2.0]);
    coordinate(&mut f, "depth", &[("standard_name", "depth"), ("units", "m"), ("positive", "down")], vec![5.0, 0.5]);
    let lat = (0..ny).map(|j| 45.03 - 0.005 * j as f64).collect();
    coordinate(&mut f, "lat", &[("standard_name", "latitude"), ("units", "degrees_north")], lat);
    let lon = (0..nx).map(|i| -30.02 + 0.005 * i as f64).collect();
    coordinate(&mut f, "lon", &[("standard_name", "longitude"), ("units", "degrees_east")], lon);
    for (name, standard, phase) in [("uo", "eastward_sea_water_velocity", 0.0), ("vo", "northward_sea_water_velocity", 1.0)] {
        let mut var = f.add_variable::<i16>(name, &["time", "depth", "lat", "lon"]).expect("velocity");
        var.put_attribute("standard_name", standard).expect("attribute");
        var.put_attribute("units", "m s-1").expect("attribute");
        var.put_attribute("scale_factor", 0.0001).expect("attribute");
        var.put_attribute("add_offset", 0.0).expect("attribute");
        var.put_attribute("_FillValue", -32767i16).expect("attribute");
        let mut values: Vec<i16> = (0..nt * nz * ny * nx).map(|q| (500.0 * (q as f64 * 0.37 + phase).sin()) as i16).collect();
        values[nz * ny * nx + ny * nx + 10] = -32767;
        var.put_values(&values, ..).expect("values");
    }
}

#[cfg(feature = "netcdf")]
#[test]
fn an_ocean_products_netcdf4_file_in_longitude_and_latitude_runs() {
    let sb = Sandbox::new();
    // Written under another name, then copied: the HDF5 library under netCDF-4 locks a file
    // it writes and opens it without close-on-exec, so a process another test spawns at that
    // moment can inherit the locked file until it exits, and the harness's open below then
    // fails ("NetCDF: HDF error", seen once in CI). The copy is a new file no one holds.
    let written = sb.path().join("ocean-written.nc");
    ocean_file(&written);
    let path = sb.path().join("ocean.nc");
    std::fs::copy(&written, &path).expect("copy the record");
    let run = tank_run(&sb, "tank", "ocean", &strs(&on_file("netcdf", &path.display().to_string())));
    assert_eq!(code(&run.status), Some(0), "stderr: {}", stderr(&run));
    assert!(!stderr(&run).contains("HDF5"), "no library diagnostics: {}", stderr(&run));
    // Projected about the grid's centre: the workspace, the record's extent, is centred on 0.
    let resolved = sb.read("ocean/scenario.toml");
    let line = resolved.lines().find(|l| l.starts_with("workspace = ")).expect("workspace");
    let w: Vec<f64> =
        line.trim_start_matches("workspace = [").trim_end_matches(']').split(',').map(|v| v.trim().parse().expect("number")).collect();
    assert!((w[0] + w[2]).abs() < 1e-6 && (w[1] + w[3]).abs() < 1e-6, "{line}");
    // 0.04 degrees of longitude at 45.015 N and 0.03 of latitude, in metres.
    let deg = 6_371_000.0 * std::f64::consts::PI / 180.0;
    assert!((w[2] - w[0] - deg * 0.04 * 45.015f64.to_radians().cos()).abs() < 1e-3, "{line}");
    assert!((w[3] - w[1] - deg * 0.03).abs() < 1e-3, "{line}");
}
