//! `harness plot`, and the plots `run` and `sweep` draw when they finish: every chart is a
//! non-empty PNG and SVG, and a run also gets its animation.

use std::path::Path;
use std::time::Duration;

use gyreswarm_tests::{Sandbox, code, stderr, stdout};

const DEADLINE: Duration = Duration::from_secs(240);

/// Each of `names` exists in `dir` as a real PNG and a real SVG.
fn assert_charts(dir: &Path, names: &[&str]) {
    for name in names {
        let png = std::fs::read(dir.join(format!("{name}.png"))).unwrap_or_else(|e| panic!("{name}.png: {e}"));
        assert!(png.len() > 5_000 && png.starts_with(b"\x89PNG\r\n\x1a\n"), "{name}.png is not a drawn PNG ({} bytes)", png.len());
        let svg = std::fs::read_to_string(dir.join(format!("{name}.svg"))).unwrap_or_else(|e| panic!("{name}.svg: {e}"));
        assert!(svg.contains("<svg") && svg.contains("<text") && svg.trim_end().ends_with("</svg>"), "{name}.svg is not a drawn SVG");
    }
}

#[test]
fn a_run_draws_its_charts_and_plot_draws_them_again() {
    let sb = Sandbox::new();
    let args = ["run", "--in-process", "--robots", "60", "--set", "t_end=30", "--out", "r", "--quiet"];
    let out = sb.run(sb.harness().args(args), DEADLINE);
    assert_eq!(code(&out.status), Some(0), "stderr: {}", stderr(&out));
    let plots = sb.path().join("r/plots");
    let charts = ["population", "rmse", "effort", "swarm"];
    assert_charts(&plots, &charts);
    let gif = std::fs::read(plots.join("swarm.gif")).expect("swarm.gif");
    assert!(gif.starts_with(b"GIF89a") && gif.len() > 10_000, "swarm.gif is not an animation");
    // Snapshots at t = 0, 10, 20, 30: four frames of 60 robots.
    assert_eq!(sb.read("r/snapshots.csv").lines().count(), 1 + 4 * 60);

    std::fs::remove_dir_all(&plots).expect("remove plots");
    let again = sb.run(sb.harness().args(["plot", "r"]), DEADLINE);
    assert_eq!(code(&again.status), Some(0), "stderr: {}", stderr(&again));
    assert!(stdout(&again).contains("9 files"), "{}", stdout(&again));
    assert_charts(&plots, &charts);

    // Several runs on one chart.
    let other = ["run", "baseline", "--in-process", "--robots", "60", "--set", "t_end=30", "--out", "b", "--quiet", "--no-plot"];
    let baseline = sb.run(sb.harness().args(other), DEADLINE);
    assert_eq!(code(&baseline.status), Some(0), "stderr: {}", stderr(&baseline));
    let both = sb.run(sb.harness().args(["plot", "r", "b", "--out", "cmp"]), DEADLINE);
    assert_eq!(code(&both.status), Some(0), "stderr: {}", stderr(&both));
    assert_charts(&sb.path().join("cmp"), &["rmse", "effort"]);
    assert!(sb.read("cmp/rmse.svg").contains("baseline"), "the comparison does not name the baseline run");

    let none =
        sb.run(sb.harness().args(["run", "--in-process", "--robots", "20", "--set", "t_end=5", "--out", "q", "--no-plot"]), DEADLINE);
    assert_eq!(code(&none.status), Some(0), "stderr: {}", stderr(&none));
    assert!(!sb.path().join("q/plots").exists(), "--no-plot drew plots");
}

#[test]
fn a_sweep_over_omega_and_eps_draws_its_curves_and_its_final_rmse_map() {
    let sb = Sandbox::new();
    let file = "name = \"oe\"\nbase = \"ring\"\nseeds = 1\n[set]\nrobots = 30\nt_end = 20\n\
                [grid]\n\"flow.omega\" = [0.3, 0.4]\n\"flow.eps\" = [0, 5]\n";
    std::fs::write(sb.path().join("oe.toml"), file).expect("write");
    let out = sb.run(sb.harness().args(["sweep", "oe.toml", "--out", "s", "--quiet"]), DEADLINE);
    assert_eq!(code(&out.status), Some(0), "stderr: {}", stderr(&out));
    assert_charts(&sb.path().join("s/plots"), &["rmse", "effort", "final_rmse"]);
    // The map names its axes and shows a value per box.
    let map = sb.read("s/plots/final_rmse.svg");
    assert!(map.contains("omega") && map.contains("eps"), "the map's axes are not named");
    // Sweeps keep no snapshots unless asked.
    assert!(!sb.path().join("s/p000-s1/snapshots.csv").exists());
}

#[test]
fn plot_refuses_a_directory_that_is_neither_a_run_nor_a_sweep() {
    let sb = Sandbox::new();
    std::fs::create_dir(sb.path().join("empty")).expect("mkdir");
    let out = sb.run(sb.harness().args(["plot", "empty"]), DEADLINE);
    assert_eq!(code(&out.status), Some(1));
    assert!(stderr(&out).contains("neither a run directory") && stderr(&out).contains("empty"), "{}", stderr(&out));
}
