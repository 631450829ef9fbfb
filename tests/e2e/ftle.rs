//! `harness ftle`: the field of the default scenario's flow on a small grid, written as CSV,
//! NumPy and JSON and drawn as PNG and SVG; bad flags are refused naming the flag.

use std::time::Duration;

use gyreswarm_tests::{Sandbox, code, stderr, stdout};

const DEADLINE: Duration = Duration::from_secs(60);

#[test]
fn ftle_writes_the_field_as_csv_npy_json_and_a_heat_map() {
    let sb = Sandbox::new();
    let out = sb.run(sb.harness().args(["ftle", "--grid", "41,41", "--horizon", "10", "--out", "f"]), DEADLINE);
    assert_eq!(code(&out.status), Some(0), "stderr: {}", stderr(&out));
    assert!(stdout(&out).contains("41 x 41 grid, forward"), "{}", stdout(&out));

    let npy = std::fs::read(sb.path().join("f/ftle.npy")).expect("ftle.npy");
    assert!(npy.starts_with(b"\x93NUMPY\x01\x00"), "not an .npy v1.0 file");
    let header_len = usize::from(u16::from_le_bytes([npy[8], npy[9]]));
    let header = std::str::from_utf8(&npy[10..10 + header_len]).expect("an ASCII header");
    assert!(header.contains("'descr': '<f8'") && header.contains("'fortran_order': False"), "{header}");
    assert!(header.contains("'shape': (41, 41)"), "{header}");
    assert_eq!(npy.len(), 10 + header_len + 8 * 41 * 41);

    let csv = sb.read("f/ftle.csv");
    assert_eq!(csv.lines().next(), Some("x,y,ftle"));
    assert_eq!(csv.lines().count(), 1 + 41 * 41);

    let meta = sb.json("f/ftle.json");
    assert_eq!(meta["grid"]["nx"], 41);
    assert_eq!(meta["grid"]["ny"], 41);
    assert_eq!(meta["direction"], "forward");
    assert_eq!(meta["horizon"], 10.0);
    assert_eq!(meta["steps"], 200);
    let (min, max) = (meta["min"].as_f64().expect("min"), meta["max"].as_f64().expect("max"));
    assert!(min < max && max > 0.0, "min {min} max {max}");

    let png = std::fs::read(sb.path().join("f/ftle.png")).expect("ftle.png");
    assert!(png.starts_with(b"\x89PNG\r\n\x1a\n") && png.len() > 5_000, "ftle.png is not a drawn PNG ({} bytes)", png.len());
    let svg = sb.read("f/ftle.svg");
    assert!(svg.contains("<svg") && svg.contains("FTLE") && svg.trim_end().ends_with("</svg>"), "ftle.svg is not a drawn SVG");

    // Backward, with a step of the caller's.
    let back =
        sb.run(sb.harness().args(["ftle", "--grid", "5,4", "--horizon", "2", "--backward", "--step", "0.5", "--out", "b"]), DEADLINE);
    assert_eq!(code(&back.status), Some(0), "stderr: {}", stderr(&back));
    let meta = sb.json("b/ftle.json");
    assert_eq!(meta["direction"], "backward");
    assert_eq!(meta["steps"], 4);
    let npy = std::fs::read(sb.path().join("b/ftle.npy")).expect("ftle.npy");
    assert!(String::from_utf8_lossy(&npy[..128]).contains("'shape': (4, 5)"));
}

#[test]
fn bad_ftle_flags_are_refused_naming_the_flag() {
    let sb = Sandbox::new();
    let cases: [(&[&str], &str); 6] = [
        (&["--grid", "2,40"], "--grid"),
        (&["--grid", "forty"], "--grid"),
        (&["--horizon", "0"], "--horizon"),
        (&["--horizon", "-5"], "--horizon"),
        (&["--step", "0"], "--step"),
        (&["--step", "1e-12"], "--step"),
    ];
    for (flags, flag) in cases {
        let out = sb.run(sb.harness().arg("ftle").args(flags).args(["--out", "x"]), DEADLINE);
        let err = stderr(&out);
        assert_eq!(code(&out.status), Some(1), "{flags:?}: {err}");
        assert!(err.contains(flag) && !err.contains("panicked"), "{flags:?}: {err}");
        assert!(!sb.path().join("x").exists(), "{flags:?} made the output directory");
    }
}
