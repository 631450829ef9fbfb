//! Case III of `harness reproduce`: the swarm on the synthetic tank record (the paper's
//! measured tank data is not public), a sweep of the control speed c for each auction period
//! T_a (T_c = 0.8 T_a), and the passive swarm: the final RMSE against c (the paper's Fig. 14a),
//! the RMSE over time (Fig. 14b) and the passive against the controlled population (Fig. 13).

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context;

use super::{Results, Study, mean_of, rel, stat};
use crate::plot::{self, OverTime, figure};

/// Case III's part of the report, with its figures in `out/figures/`.
pub(super) fn section(
    study: &Study,
    out: &Path,
    studied: &mut std::collections::BTreeMap<String, Results>,
    r: &mut String,
) -> anyhow::Result<()> {
    let figures = out.join("figures");
    let mut sweeps = Vec::new();
    for &ta in &study.tank_ta {
        let name = format!("case3-ta{ta}");
        let res = studied.remove(&name).with_context(|| format!("sweep `{name}` has no results"))?;
        sweeps.push((ta, res));
    }
    let reference = studied.remove("case3-reference").context("sweep `case3-reference` has no results")?;
    let passive = reference.mean("controller.policy", "passive");

    // Fig. 14a: final RMSE against c, a line per T_a (mean and sd over seeds).
    let mut lines = Vec::new();
    for (i, (ta, res)) in sweeps.iter().enumerate() {
        let mut points = Vec::new();
        let mut sd = Vec::new();
        for &c in &study.tank_c {
            if let Some(m) = res.mean("controller.c", &c.to_string()) {
                let (mean, s) = plot::mean_sd(&m.rmse_final);
                points.push((c, mean));
                sd.push(s);
            }
        }
        let mut series = figure::Series::line(format!("T_a = {ta} s, T_c = {} s", 0.8 * ta), points, i);
        series.sd = Some(sd);
        series.markers = true;
        lines.push(series);
    }
    if let Some(p) = passive {
        let level = mean_of(&p.rmse_final);
        let (lo, hi) = (study.tank_c.first().copied().unwrap_or(0.0), study.tank_c.last().copied().unwrap_or(1.0));
        let mut s = figure::Series::line("passive (no control)", vec![(lo, level), (hi, level)], 7);
        s.dashed = true;
        lines.push(s);
    }
    let chart = figure::Lines {
        title: "Case III (synthetic tank): final RMSE against the control speed c".into(),
        x_desc: "c (m/s)".into(),
        y_desc: "final RMSE (robots)".into(),
        series: lines,
        ..figure::Lines::default()
    };
    let size = (900, 560);
    figure::save(&chart, &figures, "case3-final-rmse", size)?;

    // Fig. 14b: RMSE over time for every (c, T_a), and the passive swarm.
    let mut series = Vec::new();
    let mut colour = 0;
    for (ta, res) in &sweeps {
        for &c in &study.tank_c {
            if let Some(m) = res.mean("controller.c", &c.to_string()) {
                let mut s = figure::Series::line(format!("T_a = {ta}, c = {c}"), m.rmse_curve(), colour);
                s.dashed = colour >= 8;
                series.push(s);
                colour += 1;
            }
        }
    }
    if let Some(p) = passive {
        let mut s = figure::Series::line("passive", p.rmse_curve(), 7);
        s.dashed = true;
        series.push(s);
    }
    let mut chart = OverTime::Rmse.chart("Case III (synthetic tank): RMSE over time (mean over seeds)", series);
    chart.x_desc = "t (s)".into();
    figure::save(&chart, &figures, "case3-rmse", size)?;

    // The table and the best setting.
    writeln!(r, "## Case III: the tank (SYNTHETIC data)\n")?;
    writeln!(
        *r,
        "The paper's tank PIV record is not public, so this case runs on the **synthetic** stand-in of `harness flow \
         synth-tank` (README, \"Gridded flows and the synthetic tank\"): 3 x 4 cylinder gyres in a 0.6 m tank, 39 x 39 \
         nodes at 7.5 Hz for 60 s, looped. Its numbers say how the controller does in a tank-like flow, not what the \
         paper measured. As in the paper only the two centre cells are the workspace; {} robots start uniformly in the \
         two and are all desired in the upper one; T_c = 0.8 T_a; t = {} s; {} seeds per point. The RMSE is over the two \
         cells: a swarm entirely in the upper cell scores 0, one that has left the workspace {:.0}, one entirely in the \
         lower cell {}.\n",
        study.tank_robots,
        study.tank_t_end,
        study.seeds_case3,
        f64::from(study.tank_robots) / 2f64.sqrt(),
        study.tank_robots
    )?;
    writeln!(*r, "| T_a (s) | {} |", study.tank_c.iter().map(|c| format!("c = {c} m/s")).collect::<Vec<_>>().join(" | "))?;
    writeln!(*r, "|---|{}", "---|".repeat(study.tank_c.len()))?;
    let mut best: Option<(f64, f64, f64)> = None;
    for (ta, res) in &sweeps {
        let mut cells = Vec::new();
        for &c in &study.tank_c {
            match res.mean("controller.c", &c.to_string()) {
                Some(m) => {
                    let v = mean_of(&m.rmse_final);
                    if best.is_none_or(|(b, _, _)| v < b) {
                        best = Some((v, c, *ta));
                    }
                    cells.push(stat(&m.rmse_final));
                }
                None => cells.push("-".into()),
            }
        }
        writeln!(*r, "| {ta} | {} |", cells.join(" | "))?;
    }
    writeln!(*r)?;
    let passive_rmse = passive.map_or(f64::NAN, |p| mean_of(&p.rmse_final));
    writeln!(*r, "Passive swarm (no control): final RMSE {}.\n", passive.map_or("-".into(), |p| stat(&p.rmse_final)))?;
    if let Some((v, c, ta)) = best {
        // The best c for each T_a: where between too little effort and too much it lies.
        let per_ta: Vec<String> = sweeps
            .iter()
            .filter_map(|(ta, res)| {
                let (c, v) = study
                    .tank_c
                    .iter()
                    .filter_map(|&c| res.mean("controller.c", &c.to_string()).map(|m| (c, mean_of(&m.rmse_final))))
                    .min_by(|a, b| a.1.total_cmp(&b.1))?;
                Some(format!("c = {c} m/s at T_a = {ta} s ({v:.2})"))
            })
            .collect();
        writeln!(
            *r,
            "The lowest final RMSE, {v:.2}, comes at c = {c} m/s and T_a = {ta} s, against {passive_rmse:.2} for the passive \
             swarm ({:.0}% less). The best control speed for each auction period: {}. The paper draws the same lesson from \
             its tank: the result depends on matching the control effort a vehicle can exert, the auction period and the \
             flow's own time scales.\n",
            100.0 * (1.0 - v / passive_rmse),
            per_ta.join("; ")
        )?;
    }
    // Fig. 12: the FTLE of the record's temporal mean, with the tank's 3 x 4 cells over it.
    if let Some(ftle) = mean_ftle(&figures)? {
        writeln!(
            *r,
            "The cells follow the ridges of the FTLE of the record's temporal mean (forward, T = 20 s; the paper's Fig. \
             12), here with all twelve cells of the tank drawn:\n\n![Case III FTLE of the mean flow]({})\n",
            rel(out, &ftle)
        )?;
    }
    writeln!(*r, "![Case III final RMSE against c](figures/case3-final-rmse.png)\n")?;
    writeln!(*r, "![Case III RMSE over time](figures/case3-rmse.png)\n")?;

    // Fig. 13: the passive and a controlled swarm at the end (the runs' own plots).
    let controlled = best.and_then(|(_, c, ta)| {
        let (_, res) = sweeps.iter().find(|(t, _)| *t == ta)?;
        res.point("controller.c", &c.to_string()).and_then(|p| res.first_run(p))
    });
    let passive_run = reference.point("controller.policy", "passive").and_then(|p| reference.first_run(p));
    for (label, dir) in [("passive (no control)", passive_run), ("controlled, the best setting", controlled)] {
        let Some(dir) = dir.filter(|d| d.join("summary.json").exists()) else { continue };
        plot::plot_run(&dir)?;
        writeln!(*r, "![Case III, {label}: final population]({})\n", rel(out, &dir.join("plots/population.png")))?;
    }
    Ok(())
}

/// The forward FTLE (T = 20 s) of the built-in tank record's temporal mean on a 121 x 121
/// grid, drawn with the whole 3 x 4 grid of cells into `figures/case3-ftle.png`.
fn mean_ftle(figures: &Path) -> anyhow::Result<Option<std::path::PathBuf>> {
    let overrides = scenario::Overrides { set: vec!["flow.data.mean=true".into()], ..Default::default() };
    let tank = scenario::resolve(Some("tank"), &overrides)?.scenario;
    let flow = tank.build_flow().context("cannot build the tank's mean flow")?;
    let params = world::FtleParams::new(121, 121, 0.0, 20.0);
    let field = world::ftle(flow.as_ref(), &params).context("cannot compute the tank's FTLE")?;
    let map = cellmap::CellMap::grid(tank.flow.cols, tank.flow.rows, tank.flow.bounds())?;
    let drawn = plot::ftle::draw(&field, map, "Case III (synthetic tank), temporal mean", ("m", "s"), &figures.join("case3-ftle"))?;
    Ok(drawn.into_iter().find(|p| p.extension().is_some_and(|e| e == "png")))
}
