//! The example policy in a swarm: a harness built with it registered runs it in-process, as
//! a user's crate would, and every robot ends up holding a wanted cell.

use clap::Parser;

#[test]
fn a_ring_swarm_of_station_keepers_empties_the_unwanted_centre_and_holds_the_ring() {
    agent::policy::install(station_keeping::registry()).expect("the test's process installs its policies once");
    let dir = tempfile::tempdir().expect("a scratch directory");
    let out = dir.path().join("run");
    let args = ["harness", "run", "ring", "--in-process", "--robots", "40", "--seed", "3", "--set", "t_end=40"];
    let cli = harness::Cli::parse_from(args.into_iter().map(String::from).chain([
        "--set".into(),
        "controller.policy=\"station-keeping\"".into(),
        "--out".into(),
        out.display().to_string(),
        "--quiet".into(),
        "--no-plot".into(),
    ]));
    let code = harness::run(cli).expect("the run");
    assert_eq!(code, std::process::ExitCode::SUCCESS);
    let population = std::fs::read_to_string(out.join("population.csv")).expect("population.csv");
    let header: Vec<&str> = population.lines().next().expect("a header").split(',').collect();
    let last: Vec<&str> = population.lines().last().expect("rows").split(',').collect();
    let count = |cell: u32| -> u32 {
        let at = header.iter().position(|h| *h == format!("cell_{cell}")).expect("a column per cell");
        last[at].parse().expect("a count")
    };
    // The Ring wants the 12 outer cells of the 4 x 4 grid and none of the centre's 4.
    let centre = [5, 6, 9, 10].map(count);
    let first: Vec<&str> = population.lines().nth(1).expect("the first row").split(',').collect();
    let at = |cell: u32| header.iter().position(|h| *h == format!("cell_{cell}")).expect("column");
    let at_start: u32 = [5, 6, 9, 10].iter().map(|&c| first[at(c)].parse::<u32>().expect("count")).sum();
    assert!(at_start > 0, "some robots start in the centre, so the test means something");
    assert_eq!(centre, [0; 4], "every robot left the unwanted centre: {population}");
    let ring: u32 = (0..16).filter(|c| ![5, 6, 9, 10].contains(c)).map(count).sum();
    assert_eq!(ring, 40, "and holds a ring cell");
    // Holding station against the flow takes effort (a passive swarm's is 0).
    let effort: f64 = last[header.iter().position(|h| *h == "effort_mean").expect("effort_mean")].parse().expect("a number");
    assert!(effort > 0.0, "effort_mean {effort}");
}
