//! `harness reproduce`: the paper's Cases I, II and III as a set of sweeps, then `REPORT.md` with
//! tables beside the paper's Table 1, plots and a paragraph per case computed from the
//! results. Each sweep is written out as an ordinary sweep file next to its results, so any
//! part can be rerun or changed with `harness sweep`; running `reproduce` again resumes.
//!
//! The full version runs the paper's setting (N = 500, t = 450, the Case I flow of
//! `ring`): Case I with Ring at T_c = 1..10, Block and L-shape at T_c = 5 and 10, the
//! baseline and the passive swarm, 5 seeds each; Case II on a 5 x 5 grid of (omega, eps) around
//! (5 pi / 40, 5), Ring at T_c = 8 and L-shape at T_c = 5, 10 seeds each, with the baseline and
//! the passive swarm at the centre of the grid. `--quick` keeps every part at a small size
//! (N = 100, t = 60, 2 seeds, fewer grid values) to check the pipeline, not the science.
//! Case III (`tank`) sweeps c for each T_a on the synthetic tank record, beside the passive
//! swarm; `--case` picks which cases run.

use std::f64::consts::PI;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use anyhow::Context;

use crate::plot::{self, Mean, OverTime, figure};
use crate::sweep::{self, SweepIndex};

mod tank;

/// The paper's Table 1: final RMSE at t = 450 in the time-invariant flow.
pub const TABLE1: [(&str, f64, f64); 9] = [
    ("ring", 2.0, 12.99),
    ("ring", 5.0, 5.98),
    ("ring", 8.0, 3.45),
    ("ring", 9.0, 3.49),
    ("ring", 10.0, 3.66),
    ("block", 5.0, 11.21),
    ("block", 10.0, 12.72),
    ("l-shape", 5.0, 30.09),
    ("l-shape", 10.0, 30.45),
];

/// The paper's baseline RMSE (Table 1's caption).
pub const TABLE1_BASELINE: f64 = 4.09;

/// The sizes of one version of the study.
#[derive(Debug, Clone)]
pub struct Study {
    pub quick: bool,
    /// Which of the paper's cases to run (1, 2, 3); the report covers those with results.
    pub cases: Vec<u32>,
    /// Case III (the synthetic tank): swarm size, run length (s), seeds, the control speeds
    /// c (m/s) and auction periods T_a (s) swept, T_c = 0.8 T_a as in the paper.
    pub tank_robots: u32,
    pub tank_t_end: f64,
    pub seeds_case3: u32,
    pub tank_c: Vec<f64>,
    pub tank_ta: Vec<f64>,
    pub robots: u32,
    pub t_end: f64,
    pub seeds_case1: u32,
    pub seeds_case2: u32,
    pub ring_tc: Vec<f64>,
    pub omegas: Vec<f64>,
    pub epss: Vec<f64>,
}

impl Study {
    pub fn full() -> Study {
        Study {
            quick: false,
            cases: vec![1, 2, 3],
            tank_robots: 500,
            tank_t_end: 120.0,
            seeds_case3: 5,
            tank_c: vec![0.0025, 0.005, 0.01, 0.02, 0.04],
            tank_ta: vec![5.0, 10.0, 20.0],
            robots: 500,
            t_end: 450.0,
            seeds_case1: 5,
            seeds_case2: 10,
            ring_tc: (1..=10).map(f64::from).collect(),
            omegas: [1.0, 3.0, 5.0, 7.0, 9.0].iter().map(|k| k * PI / 40.0).collect(),
            epss: vec![1.0, 3.0, 5.0, 7.0, 9.0],
        }
    }

    pub fn quick() -> Study {
        Study {
            quick: true,
            cases: vec![1, 2, 3],
            tank_robots: 100,
            tank_t_end: 30.0,
            seeds_case3: 2,
            tank_c: vec![0.005, 0.02],
            tank_ta: vec![5.0, 10.0],
            robots: 100,
            t_end: 60.0,
            seeds_case1: 2,
            seeds_case2: 2,
            ring_tc: vec![2.0, 5.0, 8.0, 10.0],
            omegas: [3.0, 5.0].iter().map(|k| k * PI / 40.0).collect(),
            epss: vec![3.0, 5.0],
        }
    }

    /// The sweeps, as (name, sweep file text).
    pub fn sweeps(&self) -> Vec<(String, String)> {
        let list = |v: &[f64]| v.iter().map(|x| format!("{x}")).collect::<Vec<_>>().join(", ");
        let head = |name: &str, base: &str, seeds: u32| {
            format!("name = \"{name}\"\nbase = \"{base}\"\nseeds = {seeds}\n[set]\nrobots = {}\nt_end = {}\n", self.robots, self.t_end)
        };
        let centre = (5.0 * PI / 40.0, 5.0);
        // A Case II sweep: a controller at a fixed T_c over the (omega, eps) grid.
        let periodic = |name: &str, base: &str, t_c: u32| {
            let grid = format!("[grid]\n\"flow.omega\" = [{}]\n\"flow.eps\" = [{}]\n", list(&self.omegas), list(&self.epss));
            (name.to_string(), format!("{}\"controller.T_c\" = {t_c}\n{grid}", head(name, base, self.seeds_case2)))
        };
        let mut all = vec![
            (
                "case1-ring".into(),
                // The Ring sweep keeps a few snapshots for the swarm picture.
                format!(
                    "{}snapshot_every_s = {}\n[grid]\n\"controller.T_c\" = [{}]\n",
                    head("case1-ring", "ring", self.seeds_case1),
                    (self.t_end / 9.0).round().max(1.0),
                    list(&self.ring_tc)
                ),
            ),
            ("case1-block".into(), format!("{}[grid]\n\"controller.T_c\" = [5, 10]\n", head("case1-block", "block", self.seeds_case1))),
            (
                "case1-l-shape".into(),
                format!("{}[grid]\n\"controller.T_c\" = [5, 10]\n", head("case1-l-shape", "l-shape", self.seeds_case1)),
            ),
            (
                "case1-reference".into(),
                format!(
                    "{}[grid]\n\"controller.policy\" = [\"baseline\", \"passive\"]\n",
                    head("case1-reference", "ring", self.seeds_case1)
                ),
            ),
            periodic("case2-ring", "ring", 8),
            periodic("case2-l-shape", "l-shape", 5),
            (
                "case2-reference".into(),
                format!(
                    "{}\"flow.omega\" = {}\n\"flow.eps\" = {}\n[grid]\n\"controller.policy\" = [\"baseline\", \"passive\"]\n",
                    head("case2-reference", "ring", self.seeds_case2),
                    centre.0,
                    centre.1
                ),
            ),
        ];
        // Case III: a sweep of c per T_a (T_c follows T_a), and the passive swarm.
        let tank = |name: &str| {
            format!(
                "name = \"{name}\"\nbase = \"tank\"\nseeds = {}\n[set]\nrobots = {}\nt_end = {}\ndesired = [0, {}]\n",
                self.seeds_case3, self.tank_robots, self.tank_t_end, self.tank_robots
            )
        };
        for &ta in &self.tank_ta {
            let name = format!("case3-ta{ta}");
            let text = format!(
                "{}\"controller.T_a\" = {ta}\n\"controller.T_c\" = {}\n[grid]\n\"controller.c\" = [{}]\n",
                tank(&name),
                0.8 * ta,
                list(&self.tank_c)
            );
            all.push((name, text));
        }
        all.push(("case3-reference".into(), format!("{}[grid]\n\"controller.policy\" = [\"passive\"]\n", tank("case3-reference"))));
        all.retain(|(name, _)| self.cases.iter().any(|c| name.starts_with(&format!("case{c}-"))));
        all
    }
}

/// One sweep's results, read back from its directory.
#[derive(Debug)]
struct Results {
    dir: PathBuf,
    index: SweepIndex,
    means: Vec<Mean>,
}

impl Results {
    fn read(dir: &Path) -> anyhow::Result<Results> {
        let index = sweep::read_index(dir)?;
        let means = plot::sweep_means(dir, &index)?;
        Ok(Results { dir: dir.to_path_buf(), index, means })
    }

    /// The point whose value of `key` reads as `value` (numbers compared as numbers).
    fn point(&self, key: &str, value: &str) -> Option<usize> {
        let k = self.index.keys.iter().position(|x| x == key)?;
        self.index.points.iter().position(|p| {
            let v = p.values[k].trim_matches('"');
            v == value || matches!((v.parse::<f64>(), value.parse::<f64>()), (Ok(a), Ok(b)) if (a - b).abs() < 1e-9)
        })
    }

    fn mean(&self, key: &str, value: &str) -> Option<&Mean> {
        self.point(key, value).map(|i| &self.means[i]).filter(|m| m.runs > 0)
    }

    /// The first seed's run directory of a point.
    fn first_run(&self, point: usize) -> Option<PathBuf> {
        self.index.points[point].runs.first().map(|(_, d)| self.dir.join(d))
    }
}

/// Mean ± sd as text, with the number of seeds.
fn stat(v: &[f64]) -> String {
    let (m, sd) = plot::mean_sd(v);
    if m.is_finite() { format!("{m:.2} ± {sd:.2} (n = {})", v.len()) } else { "-".into() }
}

fn mean_of(v: &[f64]) -> f64 {
    plot::mean_sd(v).0
}

/// Run the study into `out` and write `out/REPORT.md`; returns the report's path.
pub fn run(study: &Study, out: &Path, workers: usize, quiet: bool, stop: &AtomicBool) -> anyhow::Result<Option<PathBuf>> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create `{}`", out.display()))?;
    let started = std::time::Instant::now();
    let mut studied = std::collections::BTreeMap::new();
    for (name, text) in study.sweeps() {
        let file = out.join(format!("{name}.toml"));
        std::fs::write(&file, &text).with_context(|| format!("cannot write `{}`", file.display()))?;
        let dir = out.join(&name);
        let plan = sweep::plan(&file, &dir)?;
        if !quiet {
            eprintln!("harness: reproduce: `{name}`, {} runs", plan.jobs.len());
        }
        let done = sweep::execute(&plan, &dir, workers, quiet, stop)?;
        if done.interrupted {
            return Ok(None);
        }
        if done.failed > 0 {
            anyhow::bail!("{} runs of sweep `{name}` failed (see above); run `harness reproduce` again to retry them", done.failed);
        }
        let results = Results::read(&dir)?;
        plot::draw_sweep(&dir, &results.index, &results.means)?;
        studied.insert(name, results);
    }
    let report = write_report(study, out, &mut studied, started.elapsed().as_secs_f64())?;
    Ok(Some(report))
}

/// The figures and REPORT.md, from the sweeps' directories: a section for Cases I and II
/// when all their sweeps have results, and one for Case III when its have.
fn write_report(
    study: &Study,
    out: &Path,
    studied: &mut std::collections::BTreeMap<String, Results>,
    run_s: f64,
) -> anyhow::Result<PathBuf> {
    let mut r = String::new();
    let version = if study.quick { "quick version" } else { "full version" };
    writeln!(r, "# Reproduction of Mallory, Hsieh, Forgoston & Schwartz (2013): {}\n", cases_title(studied))?;
    writeln!(
        r,
        "Written by `harness reproduce{}` ({version}); this invocation took {run_s:.0} s of wall time (one that resumes a \
         study reruns nothing already done).\n",
        if study.quick { " --quick" } else { "" }
    )?;
    if study.quick {
        writeln!(
            r,
            "**This is the quick version**: small swarms, short runs, few seeds and a reduced grid. It checks that every \
             part of the study runs; its numbers are not comparable with the paper's. Run `harness reproduce` for the \
             full study.\n"
        )?;
        if CASES12.iter().all(|n| studied.contains_key(*n)) {
            writeln!(r, "Cases I and II: N = {}, t = {}, {} seeds.\n", study.robots, study.t_end, study.seeds_case1)?;
        }
        if studied.keys().any(|k| k.starts_with("case3-")) {
            writeln!(r, "Case III: N = {}, t = {} s, {} seeds.\n", study.tank_robots, study.tank_t_end, study.seeds_case3)?;
        }
    }
    let has12 = CASES12.iter().all(|n| studied.contains_key(*n));
    let has3 = study.tank_ta.iter().all(|ta| studied.contains_key(&format!("case3-ta{ta}"))) && studied.contains_key("case3-reference");
    if has12 {
        cases12(study, out, studied, &mut r)?;
    }
    if has3 {
        tank::section(study, out, studied, &mut r)?;
    }
    let path = out.join("REPORT.md");
    std::fs::write(&path, r).with_context(|| format!("cannot write `{}`", path.display()))?;
    Ok(path)
}

/// The sweeps of Cases I and II.
const CASES12: [&str; 7] =
    ["case1-ring", "case1-block", "case1-l-shape", "case1-reference", "case2-ring", "case2-l-shape", "case2-reference"];

/// "Cases I, II and III" or whichever have results.
fn cases_title(studied: &std::collections::BTreeMap<String, Results>) -> String {
    let has12 = CASES12.iter().all(|n| studied.contains_key(*n));
    let has3 = studied.keys().any(|k| k.starts_with("case3-"));
    match (has12, has3) {
        (true, true) => "Cases I, II and III".into(),
        (true, false) => "Cases I and II".into(),
        (false, true) => "Case III".into(),
        (false, false) => "no case yet".into(),
    }
}

/// Cases I and II: their figures and their part of the report.
fn cases12(study: &Study, out: &Path, studied: &mut std::collections::BTreeMap<String, Results>, r: &mut String) -> anyhow::Result<()> {
    let mut read = |name: &str| studied.remove(name).with_context(|| format!("sweep `{name}` has no results"));
    let (ring, block, lshape, reference) = (read("case1-ring")?, read("case1-block")?, read("case1-l-shape")?, read("case1-reference")?);
    let (ring2, lshape2, reference2) = (read("case2-ring")?, read("case2-l-shape")?, read("case2-reference")?);
    let figures = out.join("figures");
    let baseline = reference.mean("controller.policy", "baseline");
    let passive = reference.mean("controller.policy", "passive");

    // Figures: RMSE and effort over time, Ring T_c values against the baseline (Fig. 6a, 7);
    // Block and L-shape (Fig. 6b, c); Case II at selected (omega, eps) (Fig. 10).
    let tc_shown: Vec<f64> = [2.0, 5.0, 8.0, 10.0].into_iter().filter(|t| study.ring_tc.contains(t)).collect();
    let mut rmse_series = Vec::new();
    let mut effort_series = Vec::new();
    for (i, tc) in tc_shown.iter().enumerate() {
        if let Some(m) = ring.mean("controller.T_c", &tc.to_string()) {
            rmse_series.push(figure::Series::line(format!("Ring, T_c = {tc}"), m.rmse_curve(), i));
            effort_series.push(figure::Series::line(format!("Ring, T_c = {tc}"), m.effort_curve(), i));
        }
    }
    if let Some(b) = baseline {
        let mut s = figure::Series::line("baseline (PID)", b.rmse_curve(), 7);
        s.dashed = true;
        rmse_series.push(s);
        let mut s = figure::Series::line("baseline (PID)", b.effort_curve(), 7);
        s.dashed = true;
        effort_series.push(s);
    }
    let size = (900, 560);
    figure::save(&OverTime::Rmse.chart("Case I, Ring (mean over seeds)", rmse_series), &figures, "case1-ring-rmse", size)?;
    figure::save(&OverTime::Effort.chart("Case I, Ring (mean over seeds)", effort_series), &figures, "case1-ring-effort", size)?;
    for (res, name, title) in [(&block, "case1-block-rmse", "Block"), (&lshape, "case1-l-shape-rmse", "L-shape")] {
        let series = ["5", "10"]
            .iter()
            .enumerate()
            .filter_map(|(i, tc)| {
                res.mean("controller.T_c", tc).map(|m| figure::Series::line(format!("{title}, T_c = {tc}"), m.rmse_curve(), i))
            })
            .collect();
        figure::save(&OverTime::Rmse.chart(&format!("Case I, {title} (mean over seeds)"), series), &figures, name, size)?;
    }
    let centre = (5.0 * PI / 40.0, 5.0);
    for (res, name, title) in [(&ring2, "case2-ring-rmse", "Ring, T_c = 8"), (&lshape2, "case2-l-shape-rmse", "L-shape, T_c = 5")] {
        let series = selected_pairs(res, centre)
            .into_iter()
            .enumerate()
            .map(|(i, (p, label))| figure::Series::line(label, res.means[p].rmse_curve(), i))
            .collect();
        figure::save(&OverTime::Rmse.chart(&format!("Case II, {title}, selected (omega, eps)"), series), &figures, name, size)?;
    }
    // Final populations of one run each (Fig. 5 and 8): the run directories' own plots.
    let mut population_plots = Vec::new();
    let picks = [
        (&ring, ring.point("controller.T_c", "8"), "Case I, Ring, T_c = 8"),
        (&block, block.point("controller.T_c", "10"), "Case I, Block, T_c = 10"),
        (&lshape, lshape.point("controller.T_c", "5"), "Case I, L-shape, T_c = 5"),
        (&reference, reference.point("controller.policy", "passive"), "Case I, passive (no control)"),
        (&reference2, reference2.point("controller.policy", "passive"), "Case II centre, passive"),
        (&ring2, centre_point(&ring2, centre), "Case II centre, Ring, T_c = 8"),
        (&lshape2, centre_point(&lshape2, centre), "Case II centre, L-shape, T_c = 5"),
    ];
    for (res, point, label) in picks {
        if let Some(dir) = point.and_then(|p| res.first_run(p)).filter(|d| d.join("summary.json").exists()) {
            plot::plot_run(&dir)?;
            population_plots.push((label, rel(out, &dir.join("plots/population.png"))));
        }
    }

    writeln!(*r, "## Parameters\n")?;
    writeln!(
        r,
        "- Swarm: N = {} robots, uniformly placed at t = 0, run to t = {}; T_a = 10; the control law's c, d_min and the \
         flow-speed floor at the defaults of the scenario reference (README). Final RMSE is at t = {}; effort is the \
         integral of |u| dt per robot, averaged over robots.",
        study.robots, study.t_end, study.t_end
    )?;
    writeln!(
        r,
        "- Flow: the 4 x 4 wind-driven multi-gyre of eq. (2), A = 0.5, s = 20, mu = 0.005, noise intensity I = 35 \
         (the defaults); Case I has eps = 0; Case II has psi = 0 and the grid omega = {{{}}}, eps = {{{}}}. The cells \
         are always the time-invariant gyres, as in the paper.",
        study.omegas.iter().map(|o| format!("{:.4}", o)).collect::<Vec<_>>().join(", "),
        study.epss.iter().map(|e| format!("{e}")).collect::<Vec<_>>().join(", ")
    )?;
    writeln!(
        r,
        "- Seeds: {} per point in Case I, {} in Case II. Each sweep's file is beside this report (`case1-ring.toml`, ...) \
         and its runs, tables (`sweep.csv`, `aggregate.csv`) and plots are in the directory of the same name.",
        study.seeds_case1, study.seeds_case2
    )?;
    writeln!(
        r,
        "- The paper's pattern figure is lost; the patterns are our reconstruction (README, \"Built-in scenarios\"): \
         Ring = the 12 border cells, Block = the central 2 x 2, L-shape = the left column and the bottom row.\n"
    )?;

    // Case I table.
    writeln!(*r, "## Case I: time-invariant flow\n")?;
    writeln!(*r, "| pattern | T_c | final RMSE (mean ± sd over seeds) | paper (Table 1) | effort per robot | effort vs baseline |")?;
    writeln!(*r, "|---|---|---|---|---|---|")?;
    let base_effort = baseline.map_or(f64::NAN, |b| mean_of(&b.effort_final));
    let vs_base =
        |e: f64| if base_effort > 0.0 && e.is_finite() { format!("{:+.0}%", 100.0 * (e / base_effort - 1.0)) } else { "-".into() };
    let paper = |pattern: &str, tc: f64| TABLE1.iter().find(|(p, t, _)| *p == pattern && *t == tc).map(|x| x.2);
    let mut comparisons: Vec<(String, f64, f64)> = Vec::new();
    for (res, pattern, tcs) in
        [(&ring, "ring", study.ring_tc.clone()), (&block, "block", vec![5.0, 10.0]), (&lshape, "l-shape", vec![5.0, 10.0])]
    {
        for tc in tcs {
            let Some(m) = res.mean("controller.T_c", &tc.to_string()) else { continue };
            let p = paper(pattern, tc);
            if let Some(p) = p {
                comparisons.push((format!("{pattern} T_c = {tc}"), mean_of(&m.rmse_final), p));
            }
            let e = mean_of(&m.effort_final);
            writeln!(
                r,
                "| {pattern} | {tc} | {} | {} | {e:.1} | {} |",
                stat(&m.rmse_final),
                p.map_or("-".into(), |p| format!("{p:.2}")),
                vs_base(e)
            )?;
        }
    }
    if let Some(b) = baseline {
        comparisons.push(("baseline".into(), mean_of(&b.rmse_final), TABLE1_BASELINE));
        writeln!(*r, "| ring, baseline (PID) | - | {} | {TABLE1_BASELINE:.2} | {base_effort:.1} | 0% |", stat(&b.rmse_final))?;
    }
    if let Some(p) = passive {
        writeln!(*r, "| ring, passive (no control) | - | {} | - | 0.0 | - |", stat(&p.rmse_final))?;
    }
    writeln!(*r)?;
    writeln!(*r, "{}\n", case1_paragraph(&ring, &comparisons, base_effort, passive))?;
    writeln!(*r, "![Ring RMSE over time](figures/case1-ring-rmse.png)\n")?;
    writeln!(*r, "![Ring cumulative effort](figures/case1-ring-effort.png)\n")?;
    writeln!(*r, "![Ring final RMSE against T_c](case1-ring/plots/final_rmse.png)\n")?;
    writeln!(*r, "![Block RMSE over time](figures/case1-block-rmse.png)\n")?;
    writeln!(*r, "![L-shape RMSE over time](figures/case1-l-shape-rmse.png)\n")?;
    for (label, path) in population_plots.iter().filter(|(l, _)| l.starts_with("Case I,")) {
        writeln!(*r, "![{label}: final population]({path})\n")?;
    }
    if let Some(dir) = ring.point("controller.T_c", "8").and_then(|p| ring.first_run(p)) {
        let swarm = dir.join("plots/swarm.png");
        if swarm.exists() {
            writeln!(*r, "![Ring, T_c = 8: the swarm at the end]({})\n", rel(out, &swarm))?;
            writeln!(
                r,
                "An animation of the same run: [{}]({})\n",
                rel(out, &dir.join("plots/swarm.gif")),
                rel(out, &dir.join("plots/swarm.gif"))
            )?;
        }
    }

    // Case II.
    writeln!(*r, "## Case II: time-periodic flow\n")?;
    writeln!(*r, "Mean final RMSE over {} seeds per (omega, eps); rows are eps, columns omega.\n", study.seeds_case2)?;
    for (res, title) in [(&ring2, "Ring, T_c = 8"), (&lshape2, "L-shape, T_c = 5")] {
        writeln!(*r, "**{title}**\n")?;
        if let Some(map) = plot::final_rmse_map(&res.index, &res.means) {
            writeln!(*r, "| eps \\ omega | {} |", map.xs.join(" | "))?;
            writeln!(*r, "|---|{}", "---|".repeat(map.xs.len()))?;
            for (j, row) in map.values.iter().enumerate().rev() {
                let cells: Vec<String> = row.iter().map(|v| v.map_or("-".into(), |v| format!("{v:.2}"))).collect();
                writeln!(*r, "| {} | {} |", map.ys[j], cells.join(" | "))?;
            }
        }
        writeln!(*r)?;
    }
    let b2 = reference2.mean("controller.policy", "baseline");
    let p2 = reference2.mean("controller.policy", "passive");
    writeln!(
        r,
        "At the centre (omega = 5 pi / 40, eps = 5): baseline final RMSE {}, effort {}; passive swarm final RMSE {}.\n",
        b2.map_or("-".into(), |m| stat(&m.rmse_final)),
        b2.map_or("-".into(), |m| format!("{:.1}", mean_of(&m.effort_final))),
        p2.map_or("-".into(), |m| stat(&m.rmse_final))
    )?;
    writeln!(*r, "{}\n", case2_paragraph(study, &ring2, &lshape2, &ring))?;
    writeln!(*r, "![Case II Ring final RMSE map](case2-ring/plots/final_rmse.png)\n")?;
    writeln!(*r, "![Case II L-shape final RMSE map](case2-l-shape/plots/final_rmse.png)\n")?;
    writeln!(*r, "![Case II Ring RMSE over time](figures/case2-ring-rmse.png)\n")?;
    writeln!(*r, "![Case II L-shape RMSE over time](figures/case2-l-shape-rmse.png)\n")?;
    for (label, path) in population_plots.iter().filter(|(l, _)| l.starts_with("Case II")) {
        writeln!(*r, "![{label}: final population]({path})\n")?;
    }
    Ok(())
}

/// `path` relative to `base`, with forward slashes, for links in the report.
fn rel(base: &Path, path: &Path) -> String {
    path.strip_prefix(base).unwrap_or(path).to_string_lossy().replace('\\', "/")
}

/// The grid point nearest (omega, eps).
fn centre_point(res: &Results, (omega, eps): (f64, f64)) -> Option<usize> {
    let (ko, ke) = (res.index.keys.iter().position(|k| k == "flow.omega")?, res.index.keys.iter().position(|k| k == "flow.eps")?);
    let distance = |p: &sweep::SweepPoint| {
        let o: f64 = p.values[ko].parse().unwrap_or(f64::INFINITY);
        let e: f64 = p.values[ke].parse().unwrap_or(f64::INFINITY);
        ((o - omega) / omega).abs() + ((e - eps) / eps).abs()
    };
    (0..res.index.points.len()).min_by(|&a, &b| distance(&res.index.points[a]).total_cmp(&distance(&res.index.points[b])))
}

/// The centre of the grid and its best and worst points by final RMSE, with labels.
fn selected_pairs(res: &Results, centre: (f64, f64)) -> Vec<(usize, String)> {
    let finals: Vec<(usize, f64)> =
        res.means.iter().enumerate().filter(|(_, m)| m.runs > 0).map(|(i, m)| (i, mean_of(&m.rmse_final))).collect();
    let best = finals.iter().min_by(|a, b| a.1.total_cmp(&b.1)).map(|x| x.0);
    let worst = finals.iter().max_by(|a, b| a.1.total_cmp(&b.1)).map(|x| x.0);
    let mut picks = Vec::new();
    for (p, what) in [(centre_point(res, centre), "centre"), (best, "lowest final RMSE"), (worst, "highest final RMSE")] {
        if let Some(p) = p
            && res.means[p].runs > 0
            && !picks.iter().any(|(q, _)| *q == p)
        {
            picks.push((p, format!("{} ({what})", res.index.points[p].label(&res.index.keys))));
        }
    }
    picks
}

/// What agrees with the paper in Case I and what does not, from the numbers.
fn case1_paragraph(ring: &Results, comparisons: &[(String, f64, f64)], base_effort: f64, passive: Option<&Mean>) -> String {
    let mut p = String::new();
    let close: Vec<&(String, f64, f64)> = comparisons.iter().filter(|(_, ours, paper)| ((ours - paper) / paper).abs() <= 0.25).collect();
    let far: Vec<String> = comparisons
        .iter()
        .filter(|(_, ours, paper)| ((ours - paper) / paper).abs() > 0.25)
        .map(|(n, ours, paper)| format!("{n} ({ours:.2} against {paper:.2})"))
        .collect();
    let _ = write!(p, "Of the {} values compared with Table 1, {} are within 25% of the paper's", comparisons.len(), close.len());
    if close.is_empty() {
        p.push('.');
    } else {
        let list: Vec<String> = close.iter().map(|(n, o, pp)| format!("{n}: {o:.2} against {pp:.2}")).collect();
        let _ = write!(p, " ({}).", list.join("; "));
    }
    if !far.is_empty() {
        let _ = write!(p, " The others differ by more: {}.", far.join("; "));
    }
    let finals: Vec<(f64, f64)> = ring
        .index
        .points
        .iter()
        .zip(&ring.means)
        .filter_map(|(pt, m)| Some((pt.values[0].parse::<f64>().ok()?, mean_of(&m.rmse_final))))
        .filter(|(_, v)| v.is_finite())
        .collect();
    if let (Some(first), Some(last)) = (finals.first(), finals.last()) {
        let trend = if first.1 > last.1 { "falls" } else { "does not fall" };
        let _ = write!(
            p,
            " As in the paper, the Ring's final RMSE {trend} as T_c grows: {:.2} at T_c = {} and {:.2} at T_c = {}.",
            first.1, first.0, last.1, last.0
        );
    }
    if base_effort > 0.0 {
        let high: Vec<String> = ring
            .index
            .points
            .iter()
            .zip(&ring.means)
            .filter_map(|(pt, m)| {
                let tc: f64 = pt.values[0].parse().ok()?;
                (tc >= 8.0 && m.runs > 0).then(|| format!("{:.0}% at T_c = {tc}", 100.0 * (1.0 - mean_of(&m.effort_final) / base_effort)))
            })
            .collect();
        if !high.is_empty() {
            let _ = write!(
                p,
                " The auction controller uses less effort than the baseline by {} (the paper: \"approximately 20% less\").",
                high.join(", ")
            );
        }
    }
    if let Some((_, ours, paper)) = comparisons.iter().find(|(n, _, _)| n == "baseline") {
        let _ = write!(
            p,
            " Our baseline ends at RMSE {ours:.2} against the paper's {paper:.2}: the paper gives neither its PID gains nor its \
             speed, so ours (README, `[controller.baseline]`) is one choice among many, and one that holds every robot in \
             its target cell against this noise."
        );
    }
    if let Some(m) = passive {
        let _ = write!(p, " Without control the swarm ends at RMSE {:.2}, far from any controlled run.", mean_of(&m.rmse_final));
    }
    let _ = write!(
        p,
        " Block and L-shape depend on our reconstruction of the lost pattern figure, so their values are the least \
         comparable with the paper's."
    );
    p
}

/// What agrees with the paper in Case II, from the numbers.
fn case2_paragraph(study: &Study, ring2: &Results, lshape2: &Results, ring1: &Results) -> String {
    let range = |res: &Results| {
        let v: Vec<f64> = res.means.iter().filter(|m| m.runs > 0).map(|m| mean_of(&m.rmse_final)).collect();
        (v.iter().copied().fold(f64::INFINITY, f64::min), v.iter().copied().fold(f64::NEG_INFINITY, f64::max))
    };
    let (r_lo, r_hi) = range(ring2);
    let (l_lo, l_hi) = range(lshape2);
    let mut p = format!(
        "Over the grid, the Ring's mean final RMSE spans {r_lo:.2} to {r_hi:.2} (a spread of {:.2}) and the L-shape's \
         {l_lo:.2} to {l_hi:.2} (a spread of {:.2}).",
        r_hi - r_lo,
        l_hi - l_lo
    );
    let ring_lower = r_hi - r_lo < l_hi - l_lo;
    let _ = write!(
        p,
        " The paper finds the Ring's variation significantly lower than the L-shape's; here it is {}.",
        if ring_lower { "lower too" } else { "not lower" }
    );
    let tenth = 0.1 * f64::from(study.robots);
    let _ = write!(
        p,
        " The paper's L-shape values all stay within 10% of the swarm (RMSE {tenth:.0} for N = {}); here the largest is \
         {l_hi:.2}, {}.",
        study.robots,
        if l_hi <= tenth { "within it" } else { "beyond it" }
    );
    let centre = centre_point(ring2, (5.0 * PI / 40.0, 5.0)).map(|i| mean_of(&ring2.means[i].rmse_final));
    if let (Some(m), Some(c)) = (ring1.mean("controller.T_c", "8"), centre) {
        let _ = write!(
            p,
            " At the centre of the grid (omega = 5 pi / 40, eps = 5) the Ring (T_c = 8) ends at {c:.2}, against {:.2} in \
             the time-invariant flow.",
            mean_of(&m.rmse_final)
        );
    }
    // How the final RMSE moves with eps: the mean of each eps row of the map.
    for (res, name) in [(ring2, "Ring"), (lshape2, "L-shape")] {
        let Some(map) = plot::final_rmse_map(&res.index, &res.means) else { continue };
        let rows: Vec<String> = map
            .values
            .iter()
            .zip(&map.ys)
            .map(|(row, eps)| (eps, row.iter().flatten().copied().collect::<Vec<f64>>()))
            .filter(|(_, v)| !v.is_empty())
            .map(|(eps, v)| format!("{:.2} at eps = {eps}", mean_of(&v)))
            .collect();
        let _ = write!(p, " Averaged over omega, the {name}'s final RMSE is {}.", rows.join(", "));
    }
    p
}
