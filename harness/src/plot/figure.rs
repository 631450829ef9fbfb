//! The chart kinds, each drawn on any plotters backend so that one description gives the PNG
//! and the SVG (and the frames of a GIF). Text uses DejaVu Sans, embedded in the binary and
//! registered with plotters' pure-Rust `ab_glyph` renderer, so no system font library is
//! needed.

use std::path::{Path, PathBuf};
use std::sync::Once;

use anyhow::anyhow;
use cellmap::{CellMap, Shape};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use world::Flow;

/// A drawing's result on backend `DB`.
pub type Drawn<DB> = Result<(), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

/// A chart that can draw itself on any backend.
pub trait Figure {
    /// Draw on `root` (already filled white).
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Drawn<DB>;
}

const FONT: &str = "sans-serif";

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The embedded font is a valid TrueType file, so this cannot fail; if it did, text
        // would be missing from PNGs, which the plot tests would catch.
        if plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular()).is_err() {
            tracing::warn!("cannot register the embedded font; PNG text will be missing");
        }
    });
}

/// Write `fig` as `<dir>/<name>.png` and `<dir>/<name>.svg`; returns both paths.
pub fn save(fig: &impl Figure, dir: &Path, name: &str, size: (u32, u32)) -> anyhow::Result<Vec<PathBuf>> {
    register_font();
    std::fs::create_dir_all(dir).map_err(|e| anyhow!("cannot create `{}`: {e}", dir.display()))?;
    let png = dir.join(format!("{name}.png"));
    let svg = dir.join(format!("{name}.svg"));
    let failed = |path: &Path, e: &dyn std::fmt::Display| anyhow!("cannot draw `{}`: {e}", path.display());
    {
        let root = BitMapBackend::new(&png, size).into_drawing_area();
        root.fill(&WHITE).and_then(|()| fig.draw(&root)).and_then(|()| root.present()).map_err(|e| failed(&png, &e))?;
    }
    {
        let root = SVGBackend::new(&svg, size).into_drawing_area();
        root.fill(&WHITE).and_then(|()| fig.draw(&root)).and_then(|()| root.present()).map_err(|e| failed(&svg, &e))?;
    }
    Ok(vec![png, svg])
}

/// Write `frames` as an animated GIF, `delay_ms` per frame.
pub fn save_gif<F: Figure>(frames: &[F], path: &Path, size: (u32, u32), delay_ms: u32) -> anyhow::Result<PathBuf> {
    register_font();
    let failed = |e: &dyn std::fmt::Display| anyhow!("cannot draw `{}`: {e}", path.display());
    let root = BitMapBackend::gif(path, size, delay_ms).map_err(|e| failed(&e))?.into_drawing_area();
    for frame in frames {
        root.fill(&WHITE).and_then(|()| frame.draw(&root)).and_then(|()| root.present()).map_err(|e| failed(&e))?;
    }
    Ok(path.to_path_buf())
}

/// The colour of series `i`: Tableau 10, distinct and readable on white.
pub fn colour(i: usize) -> RGBColor {
    const TABLEAU: [(u8, u8, u8); 10] = [
        (31, 119, 180),
        (255, 127, 14),
        (44, 160, 44),
        (214, 39, 40),
        (148, 103, 189),
        (140, 86, 75),
        (227, 119, 194),
        (127, 127, 127),
        (188, 189, 34),
        (23, 190, 207),
    ];
    let (r, g, b) = TABLEAU[i % TABLEAU.len()];
    RGBColor(r, g, b)
}

/// One line of a `Lines` chart.
#[derive(Debug, Clone)]
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    /// A standard deviation per point, drawn as an error bar.
    pub sd: Option<Vec<f64>>,
    pub colour: usize,
    pub dashed: bool,
    /// Draw a marker at each point (for few points).
    pub markers: bool,
}

impl Series {
    pub fn line(label: impl Into<String>, points: Vec<(f64, f64)>, colour: usize) -> Series {
        Series { label: label.into(), points, sd: None, colour, dashed: false, markers: false }
    }
}

/// Line charts: y against x for several series, with a legend and optional vertical marks.
#[derive(Debug, Clone)]
pub struct Lines {
    pub title: String,
    pub x_desc: String,
    pub y_desc: String,
    pub series: Vec<Series>,
    /// Vertical lines at these x values, with a label each (events such as faults).
    pub marks: Vec<(f64, String)>,
}

fn padded(lo: f64, hi: f64) -> (f64, f64) {
    if !(lo.is_finite() && hi.is_finite()) {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-12 {
        return (lo - 0.5, hi + 0.5);
    }
    let pad = 0.04 * (hi - lo);
    (lo - pad, hi + pad)
}

impl Figure for Lines {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Drawn<DB> {
        let all = || self.series.iter().flat_map(|s| s.points.iter()).filter(|p| p.0.is_finite() && p.1.is_finite());
        let x_lo = all().map(|p| p.0).fold(f64::INFINITY, f64::min);
        let x_hi = all().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max);
        let y_hi = self
            .series
            .iter()
            .flat_map(|s| s.points.iter().enumerate().map(move |(k, p)| p.1 + s.sd.as_ref().map_or(0.0, |sd| sd[k])))
            .filter(|v| v.is_finite())
            .fold(f64::NEG_INFINITY, f64::max);
        let y_lo = all().map(|p| p.1).fold(f64::INFINITY, f64::min).min(0.0);
        let (x0, x1) = if x_lo.is_finite() { (x_lo, x_hi.max(x_lo + 1e-9)) } else { (0.0, 1.0) };
        let (y0, y1) = padded(y_lo, y_hi);
        let y0 = if y_lo >= 0.0 { 0.0 } else { y0 };
        // Small panels (a grid of charts) get smaller text and margins.
        let small = root.dim_in_pixel().0 < 450;
        let (caption, label, desc, legend) = if small { (14, 11, 12, 11) } else { (22, 15, 17, 14) };
        let mut chart = ChartBuilder::on(root)
            .caption(&self.title, (FONT, caption))
            .margin(if small { 6 } else { 12 })
            .x_label_area_size(if small { 34 } else { 45 })
            .y_label_area_size(if small { 44 } else { 65 })
            .build_cartesian_2d(x0..x1, y0..y1)?;
        chart
            .configure_mesh()
            .x_desc(&self.x_desc)
            .y_desc(&self.y_desc)
            .x_labels(if small { 5 } else { 10 })
            .y_labels(if small { 5 } else { 10 })
            .label_style((FONT, label))
            .axis_desc_style((FONT, desc))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()?;
        for (x, label) in &self.marks {
            let red = RGBColor(200, 40, 40);
            chart.draw_series(DashedLineSeries::new(vec![(*x, y0), (*x, y1)], 6, 4, red.stroke_width(2)))?;
            let style = (FONT, 14).into_font().color(&red).pos(Pos::new(HPos::Left, VPos::Top));
            chart.draw_series(std::iter::once(Text::new(format!(" {label}"), (*x, y1), style)))?;
        }
        for s in &self.series {
            let c = colour(s.colour);
            let style = c.stroke_width(2);
            let points: Vec<(f64, f64)> = s.points.iter().copied().filter(|p| p.1.is_finite()).collect();
            let anno = if s.dashed {
                chart.draw_series(DashedLineSeries::new(points.clone(), 8, 5, style))?
            } else {
                chart.draw_series(LineSeries::new(points.clone(), style))?
            };
            let dashed = s.dashed;
            anno.label(&s.label).legend(move |(x, y)| {
                let end = if dashed { x + 10 } else { x + 22 };
                PathElement::new(vec![(x, y), (end, y)], c.stroke_width(2))
            });
            if s.markers {
                chart.draw_series(points.iter().map(|&p| Circle::new(p, 4, c.filled())))?;
            }
            if let Some(sd) = &s.sd {
                let bars = s.points.iter().zip(sd).filter(|(p, d)| p.1.is_finite() && d.is_finite());
                chart.draw_series(bars.map(|(&(x, y), &d)| ErrorBar::new_vertical(x, y - d, y, y + d, c.stroke_width(1), 8)))?;
            }
        }
        if self.series.iter().any(|s| !s.label.is_empty()) {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .label_font((FONT, legend))
                .background_style(WHITE.mix(0.85))
                .border_style(RGBColor(160, 160, 160))
                .draw()?;
        }
        Ok(())
    }
}

/// Line charts side by side in a grid, `cols` to a row, under one title (small multiples, e.g.
/// one chart per cell laid out like the cells).
#[derive(Debug, Clone)]
pub struct Panels {
    pub title: String,
    pub cols: usize,
    pub panels: Vec<Lines>,
}

impl Figure for Panels {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Drawn<DB> {
        let root = root.titled(&self.title, (FONT, 22))?;
        let cols = self.cols.max(1);
        let rows = self.panels.len().div_ceil(cols).max(1);
        for (area, panel) in root.split_evenly((rows, cols)).iter().zip(&self.panels) {
            panel.draw(area)?;
        }
        Ok(())
    }
}

/// A chart over the workspace `b`, axes in length units, without grid lines.
type MapChart<'a, DB> = ChartContext<'a, DB, Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>>;

fn map_chart<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    caption: &str,
    size: u32,
    b: &cellmap::Rect,
) -> Result<MapChart<'a, DB>, DrawingAreaErrorKind<DB::ErrorType>> {
    let mut chart = ChartBuilder::on(area)
        .caption(caption, (FONT, size))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(45)
        .build_cartesian_2d(b.x0..b.x1, b.y0..b.y1)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("x (length units)")
        .y_desc("y (length units)")
        .label_style((FONT, 13))
        .axis_desc_style((FONT, 15))
        .draw()?;
    Ok(chart)
}

/// The rectangle of a cell.
fn rect(map: &CellMap, i: usize) -> ((f64, f64), (f64, f64)) {
    let Shape::Rect(r) = &map.cells()[i].shape;
    ((r.x0, r.y0), (r.x1, r.y1))
}

/// A white-to-blue scale for counts: light for few, deep blue for many.
fn count_colour(v: f64, max: f64) -> RGBColor {
    let h = if max > 0.0 { (v / max).clamp(0.0, 1.0) } else { 0.0 };
    let lerp = |a: f64, b: f64| (a + (b - a) * h).round() as u8;
    RGBColor(lerp(247.0, 8.0), lerp(251.0, 48.0), lerp(255.0, 107.0))
}

/// Panels of per-cell values over the cell map, shaded on one shared scale with the value
/// written in each cell: the paper's Fig. 5 and 8 (desired vs achieved population).
#[derive(Debug, Clone)]
pub struct CellValues {
    pub title: String,
    pub map: CellMap,
    /// Each panel's title and its values, one per cell.
    pub panels: Vec<(String, Vec<f64>)>,
    /// What the values are, for the note under the panels.
    pub value_desc: String,
}

impl Figure for CellValues {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Drawn<DB> {
        let root = root.titled(&self.title, (FONT, 22))?;
        let (body, note) = root.split_vertically(root.dim_in_pixel().1.saturating_sub(28));
        note.draw(&Text::new(
            format!("{} (shade: 0 = white to {} = dark blue)", self.value_desc, self.max().round()),
            (12, 4),
            (FONT, 15).into_font().color(&BLACK),
        ))?;
        let max = self.max();
        let b = self.map.bounds();
        for (area, (name, values)) in body.split_evenly((1, self.panels.len().max(1))).iter().zip(&self.panels) {
            let mut chart = map_chart(area, name, 18, &b)?;
            for (i, &v) in values.iter().enumerate().take(self.map.len()) {
                let (p0, p1) = rect(&self.map, i);
                chart.draw_series(std::iter::once(Rectangle::new([p0, p1], count_colour(v, max).filled())))?;
                chart.draw_series(std::iter::once(Rectangle::new([p0, p1], RGBColor(90, 90, 90).stroke_width(1))))?;
                let text = if v.fract() == 0.0 { format!("{v}") } else { format!("{v:.1}") };
                let ink = if max > 0.0 && v / max > 0.55 { WHITE } else { BLACK };
                let style = (FONT, 18).into_font().color(&ink).pos(Pos::new(HPos::Center, VPos::Center));
                chart.draw_series(std::iter::once(Text::new(text, ((p0.0 + p1.0) / 2.0, (p0.1 + p1.1) / 2.0), style)))?;
            }
        }
        Ok(())
    }
}

impl CellValues {
    fn max(&self) -> f64 {
        self.panels.iter().flat_map(|(_, v)| v.iter().copied()).filter(|v| v.is_finite()).fold(0.0, f64::max)
    }
}

/// A grid of values over two parameters, shaded with the value written in each box: the
/// paper's Fig. 9 (final RMSE over omega and eps).
#[derive(Debug, Clone)]
pub struct GridValues {
    pub title: String,
    pub x_desc: String,
    pub y_desc: String,
    pub xs: Vec<String>,
    pub ys: Vec<String>,
    /// `values[j][i]` at (`xs[i]`, `ys[j]`); `None` where nothing was run.
    pub values: Vec<Vec<Option<f64>>>,
    pub value_desc: String,
}

impl Figure for GridValues {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Drawn<DB> {
        let all = || self.values.iter().flatten().flatten().copied().filter(|v| v.is_finite());
        let (lo, hi) = (all().fold(f64::INFINITY, f64::min), all().fold(f64::NEG_INFINITY, f64::max));
        let (nx, ny) = (self.xs.len(), self.ys.len());
        let root = root.titled(&self.title, (FONT, 22))?;
        let (body, note) = root.split_vertically(root.dim_in_pixel().1.saturating_sub(28));
        let scale =
            if lo.is_finite() { format!("{} (shade: {lo:.2} = light to {hi:.2} = dark)", self.value_desc) } else { "no runs".into() };
        note.draw(&Text::new(scale, (12, 4), (FONT, 15).into_font().color(&BLACK)))?;
        let xs = self.xs.clone();
        let ys = self.ys.clone();
        let mut chart = ChartBuilder::on(&body)
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..nx as f64, 0.0..ny as f64)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc(&self.x_desc)
            .y_desc(&self.y_desc)
            .x_labels(nx * 2 + 1)
            .y_labels(ny * 2 + 1)
            .x_label_formatter(&|v| label_at(&xs, *v))
            .y_label_formatter(&|v| label_at(&ys, *v))
            .label_style((FONT, 14))
            .axis_desc_style((FONT, 17))
            .draw()?;
        for (j, row) in self.values.iter().enumerate() {
            for (i, v) in row.iter().enumerate() {
                let (p0, p1) = ((i as f64, j as f64), (i as f64 + 1.0, j as f64 + 1.0));
                let (fill, text) = match v {
                    Some(v) if v.is_finite() => {
                        let h = if hi > lo { (v - lo) / (hi - lo) } else { 0.5 };
                        (count_colour(h, 1.0), format!("{v:.2}"))
                    }
                    _ => (RGBColor(220, 220, 220), "-".to_string()),
                };
                chart.draw_series(std::iter::once(Rectangle::new([p0, p1], fill.filled())))?;
                chart.draw_series(std::iter::once(Rectangle::new([p0, p1], RGBColor(90, 90, 90).stroke_width(1))))?;
                let ink = if v.is_some_and(|v| hi > lo && (v - lo) / (hi - lo) > 0.55) { WHITE } else { BLACK };
                let style = (FONT, 15).into_font().color(&ink).pos(Pos::new(HPos::Center, VPos::Center));
                chart.draw_series(std::iter::once(Text::new(text, (i as f64 + 0.5, j as f64 + 0.5), style)))?;
            }
        }
        Ok(())
    }
}

/// The label of the box whose centre is at `v` (labels sit at half-integers).
fn label_at(labels: &[String], v: f64) -> String {
    let k = (v - 0.5).round();
    if (v - 0.5 - k).abs() < 1e-6 && k >= 0.0 && (k as usize) < labels.len() { labels[k as usize].clone() } else { String::new() }
}

/// What a robot was doing, for the colour of its dot.
pub const MODES: [(&str, RGBColor); 9] = [
    ("stay-passive", RGBColor(31, 119, 180)),
    ("stay-active", RGBColor(44, 160, 44)),
    ("leave", RGBColor(214, 39, 40)),
    ("transit", RGBColor(255, 127, 14)),
    ("hold", RGBColor(148, 103, 189)),
    ("passive", RGBColor(90, 90, 90)),
    ("outside", RGBColor(0, 0, 0)),
    ("none", RGBColor(180, 180, 180)),
    ("quarantined", RGBColor(227, 119, 194)),
];

/// The swarm at one instant over the flow's velocity field, with the cell boundaries, each
/// robot coloured by its controller mode.
#[derive(Debug)]
pub struct Swarm<'a> {
    pub title: String,
    pub map: &'a CellMap,
    pub flow: &'a dyn Flow,
    pub t: f64,
    /// Position and index into `MODES`.
    pub robots: Vec<(f64, f64, usize)>,
}

impl Figure for Swarm<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Drawn<DB> {
        let b = self.map.bounds();
        let (plot, legend) = root.split_horizontally(root.dim_in_pixel().0.saturating_sub(150));
        let mut chart = map_chart(&plot, &format!("{}  (t = {:.1})", self.title, self.t), 20, &b)?;
        // The velocity field as short arrows on a 24 x 24 grid, scaled to the largest speed.
        let n = 24;
        let (dx, dy) = (b.width() / n as f64, b.height() / n as f64);
        let field: Vec<((f64, f64), (f64, f64))> = (0..n * n)
            .map(|k| {
                let p = cellmap::Point::new(b.x0 + (k % n) as f64 * dx + dx / 2.0, b.y0 + (k / n) as f64 * dy + dy / 2.0);
                let v = self.flow.velocity(p, self.t);
                ((p.x, p.y), (v.x, v.y))
            })
            .collect();
        let vmax = field.iter().map(|(_, v)| v.0.hypot(v.1)).fold(0.0, f64::max);
        let arrow = RGBColor(170, 190, 215).stroke_width(1);
        if vmax > 0.0 {
            let len = 0.8 * dx.min(dy) / vmax;
            for ((x, y), (u, v)) in field {
                let (ex, ey) = (x + u * len, y + v * len);
                let (hx, hy) = (-(u * len) * 0.3, -(v * len) * 0.3);
                let (c, s) = (0.5f64.cos(), 0.5f64.sin());
                let head1 = (ex + hx * c - hy * s, ey + hx * s + hy * c);
                let head2 = (ex + hx * c + hy * s, ey - hx * s + hy * c);
                chart.draw_series(std::iter::once(PathElement::new(vec![(x, y), (ex, ey)], arrow)))?;
                chart.draw_series(std::iter::once(PathElement::new(vec![head1, (ex, ey), head2], arrow)))?;
            }
        }
        for i in 0..self.map.len() {
            let (p0, p1) = rect(self.map, i);
            chart.draw_series(std::iter::once(Rectangle::new([p0, p1], BLACK.stroke_width(2))))?;
        }
        chart.draw_series(self.robots.iter().map(|&(x, y, m)| Circle::new((x, y), 2, MODES[m.min(MODES.len() - 1)].1.filled())))?;
        // The legend: only the modes present, with their counts.
        let mut y = 60;
        legend.draw(&Text::new("mode (robots)", (6, y - 24), (FONT, 15).into_font().color(&BLACK)))?;
        for (m, (name, c)) in MODES.iter().enumerate() {
            let count = self.robots.iter().filter(|r| r.2 == m).count();
            if count == 0 {
                continue;
            }
            legend.draw(&Circle::new((14, y), 5, c.filled()))?;
            legend.draw(&Text::new(format!("{name} ({count})"), (26, y - 8), (FONT, 14).into_font().color(&BLACK)))?;
            y += 24;
        }
        Ok(())
    }
}
