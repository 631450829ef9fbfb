//! The chart kinds, each drawn on any plotters backend so that one description gives the PNG
//! and the SVG (and the frames of a GIF). Text uses DejaVu Sans, embedded in the binary and
//! registered with plotters' pure-Rust `ab_glyph` renderer, so no system font library is
//! needed. `Lines` takes a `Scale` per axis (linear, whole numbers, log with labelled units,
//! HDR's percentile axis), mapped by `Axis`, its plotters coordinate.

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
    /// Join the points with a line (a series of dots if not).
    pub line: bool,
    /// A thin, pale line: context beside the series that matter.
    pub light: bool,
}

impl Series {
    pub fn line(label: impl Into<String>, points: Vec<(f64, f64)>, colour: usize) -> Series {
        Series { label: label.into(), points, sd: None, colour, dashed: false, markers: false, line: true, light: false }
    }

    /// Dots at the points, not joined: events on a line (auction ticks, misses).
    pub fn dots(label: impl Into<String>, points: Vec<(f64, f64)>, colour: usize) -> Series {
        Series { line: false, ..Series::line(label, points, colour) }
    }
}

/// How an axis places values.
#[derive(Debug, Clone, Copy, Default)]
pub enum Scale {
    /// Linear, ticks chosen by plotters.
    #[default]
    Linear,
    /// Linear over whole numbers (ticks, counts): ticks only at whole numbers, labelled
    /// without decimals.
    Whole,
    /// Logarithmic: ticks at powers of ten (and 2 and 5 times them when the range is short),
    /// each labelled by the function, which names the unit (e.g. `|us| "10 µs"`). Values that
    /// are not positive cannot be placed: lines break there.
    Log(fn(f64) -> String),
    /// Quantiles q in [0, 1] on HDR's percentile axis, `log10(1 / (1 - q))`: 0%, 90%, 99%,
    /// 99.9%, ... a decade apart, and q = 1 (the maximum) at the right end, labelled `max`.
    Percentile,
}

/// Where `Scale::Percentile` puts q = 1: one decade past 99.999%, the last quantile below it
/// that profiles sample.
const PERCENTILE_MAX_AT: f64 = 6.0;

impl Scale {
    /// Where `v` sits along the axis (in the axis's own linear units), if it can be shown.
    fn place(self, v: f64) -> Option<f64> {
        match self {
            Scale::Linear | Scale::Whole => v.is_finite().then_some(v),
            Scale::Log(_) => (v.is_finite() && v > 0.0).then(|| v.log10()),
            Scale::Percentile => {
                (0.0..=1.0).contains(&v).then(|| if v >= 1.0 { PERCENTILE_MAX_AT } else { (-(1.0 - v).log10()).min(PERCENTILE_MAX_AT) })
            }
        }
    }

    /// The value at position `t` along the axis: the inverse of `place`.
    fn value_at(self, t: f64) -> f64 {
        match self {
            Scale::Linear | Scale::Whole => t,
            Scale::Log(_) => 10f64.powf(t),
            Scale::Percentile if t >= PERCENTILE_MAX_AT => 1.0,
            Scale::Percentile => 1.0 - 10f64.powf(-t),
        }
    }
}

/// An axis for plotters: a scale over a range. Values go in as they are (microseconds,
/// quantiles); the axis maps them, picks the ticks and labels them.
#[derive(Clone)]
struct Axis {
    scale: Scale,
    /// The range in placed units (see `Scale::place`).
    placed: plotters::coord::types::RangedCoordf64,
}

impl Axis {
    fn new(scale: Scale, (t0, t1): (f64, f64)) -> Axis {
        Axis { scale, placed: (t0..t1).into() }
    }

    /// Log ticks: the sparsest of 10^k, {1, 3} x 10^k, {1, 2, 5} x 10^k, {1..9} x 10^k that
    /// gives at least three within `max`, every other decade (or sparser) if the decades alone
    /// are too many.
    fn log_ticks(&self, max: usize, light: bool) -> Vec<f64> {
        let r = self.placed.range();
        let within = |mantissas: &[f64]| -> Vec<f64> {
            let (k0, k1) = (r.start.floor() as i32 - 1, r.end.ceil() as i32 + 1);
            (k0..=k1)
                .flat_map(|k| mantissas.iter().map(move |m| m * 10f64.powi(k)))
                .filter(|v| (r.start - 1e-9..=r.end + 1e-9).contains(&v.log10()))
                .collect()
        };
        let (decades, all) = (within(&[1.0]), within(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]));
        if light {
            return if all.len() <= max { all } else { decades };
        }
        if decades.len() > max {
            let step = decades.len().div_ceil(max.max(1)) as i32;
            return decades.into_iter().filter(|v| (v.log10().round() as i32).rem_euclid(step) == 0).collect();
        }
        // The sparsest set with three ticks or more, or the densest that fits.
        let mut pick = decades;
        for denser in [within(&[1.0, 3.0]), within(&[1.0, 2.0, 5.0]), all] {
            if pick.len() >= 3 || denser.len() > max {
                break;
            }
            pick = denser;
        }
        if pick.len() >= 2 {
            return pick;
        }
        // Less than a factor of two: plain ticks between the ends.
        let plain: plotters::coord::types::RangedCoordf64 = (10f64.powf(r.start)..10f64.powf(r.end)).into();
        plain.key_points(max)
    }

    /// Percentile ticks: 0%, 90%, 99%, ... and `max`; light lines halfway (50%, 95%, ...).
    fn percentile_ticks(&self, light: bool) -> Vec<f64> {
        let r = self.placed.range();
        let offset = if light { 2f64.log10() } else { 0.0 };
        let mut ticks: Vec<f64> = (0..PERCENTILE_MAX_AT as i32).map(|k| f64::from(k) + offset).collect();
        if !light {
            ticks.push(PERCENTILE_MAX_AT);
        }
        ticks.into_iter().filter(|t| (r.start - 1e-9..=r.end + 1e-9).contains(t)).map(|t| self.scale.value_at(t)).collect()
    }
}

impl Ranged for Axis {
    type FormatOption = plotters::coord::ranged1d::NoDefaultFormatting;
    type ValueType = f64;

    fn map(&self, v: &f64, limit: (i32, i32)) -> i32 {
        // A value the scale cannot place (0 on a log axis) goes to the low end; any other is
        // kept near the range so pixel arithmetic cannot overflow.
        let r = self.placed.range();
        let span = (r.end - r.start).abs().max(1e-12);
        let t = self.scale.place(*v).unwrap_or(r.start).clamp(r.start - span, r.end + span);
        self.placed.map(&t, limit)
    }

    fn key_points<H: plotters::coord::ranged1d::KeyPointHint>(&self, hint: H) -> Vec<f64> {
        let light = hint.weight().allow_light_points();
        match self.scale {
            Scale::Linear => self.placed.key_points(hint),
            Scale::Whole => self.placed.key_points(hint).into_iter().filter(|v| v.fract() == 0.0).collect(),
            Scale::Log(_) => self.log_ticks(hint.max_num_points(), light),
            Scale::Percentile => self.percentile_ticks(light),
        }
    }

    fn range(&self) -> std::ops::Range<f64> {
        let r = self.placed.range();
        self.scale.value_at(r.start)..self.scale.value_at(r.end)
    }
}

impl plotters::coord::ranged1d::ValueFormatter<f64> for Axis {
    fn format(v: &f64) -> String {
        plotters::coord::types::RangedCoordf64::format(v)
    }

    fn format_ext(&self, v: &f64) -> String {
        match self.scale {
            Scale::Linear => Self::format(v),
            Scale::Whole => format!("{v:.0}"),
            Scale::Log(label) => label(*v),
            Scale::Percentile if *v >= 1.0 => "max".into(),
            Scale::Percentile => {
                let text = format!("{:.6}", 100.0 * v);
                format!("{}%", text.trim_end_matches('0').trim_end_matches('.'))
            }
        }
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
    pub x_scale: Scale,
    pub y_scale: Scale,
    /// Where the legend goes: a corner the lines leave empty.
    pub legend: SeriesLabelPosition,
}

impl Default for Lines {
    fn default() -> Lines {
        Lines {
            title: String::new(),
            x_desc: String::new(),
            y_desc: String::new(),
            series: Vec::new(),
            marks: Vec::new(),
            x_scale: Scale::Linear,
            y_scale: Scale::Linear,
            legend: SeriesLabelPosition::UpperRight,
        }
    }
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

/// `padded` for a log axis, in decades: a little room at each end.
fn padded_log(lo: f64, hi: f64) -> (f64, f64) {
    if !(lo.is_finite() && hi.is_finite()) {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-9 {
        return (lo - 0.5, hi + 0.5);
    }
    let pad = 0.05 * (hi - lo);
    (lo - pad, hi + pad)
}

impl Lines {
    /// Each axis's ends, in placed units (see `Scale::place`): linear x spans the data, linear
    /// y runs from 0 (or below, for negative data) to just above the highest point or error
    /// bar, a log axis has a little room at both ends, and a percentile axis spans the data.
    fn extent(&self) -> ((f64, f64), (f64, f64)) {
        let (xs, ys) = (self.x_scale, self.y_scale);
        let all = || self.series.iter().flat_map(|s| s.points.iter()).filter_map(move |p| Some((xs.place(p.0)?, ys.place(p.1)?)));
        let x_lo = all().map(|p| p.0).fold(f64::INFINITY, f64::min);
        let x_hi = all().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max);
        let y_hi = self
            .series
            .iter()
            .flat_map(|s| s.points.iter().enumerate().map(move |(k, p)| p.1 + s.sd.as_ref().map_or(0.0, |sd| sd[k])))
            .filter_map(|v| ys.place(v))
            .fold(f64::NEG_INFINITY, f64::max);
        let y_lo = all().map(|p| p.1).fold(f64::INFINITY, f64::min);
        let spanned = |lo: f64, hi: f64| if lo.is_finite() { (lo, hi.max(lo + 1e-9)) } else { (0.0, 1.0) };
        let x = match xs {
            Scale::Log(_) => padded_log(x_lo, x_hi),
            Scale::Linear | Scale::Whole | Scale::Percentile => spanned(x_lo, x_hi),
        };
        let y = match ys {
            Scale::Linear | Scale::Whole => {
                let y_lo = y_lo.min(0.0);
                let (y0, y1) = padded(y_lo, y_hi);
                (if y_lo >= 0.0 { 0.0 } else { y0 }, y1)
            }
            Scale::Log(_) => padded_log(y_lo, y_hi),
            Scale::Percentile => spanned(y_lo, y_hi),
        };
        (x, y)
    }

    /// The stretches of `s` to draw as lines: on linear axes its points with a finite y, on
    /// other scales broken wherever a point cannot be placed (a zero on a log axis).
    fn runs(&self, s: &Series) -> Vec<Vec<(f64, f64)>> {
        if matches!((self.x_scale, self.y_scale), (Scale::Linear, Scale::Linear)) {
            return vec![s.points.iter().copied().filter(|p| p.1.is_finite()).collect()];
        }
        let mut runs: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
        for &p in &s.points {
            let shown = self.x_scale.place(p.0).is_some() && self.y_scale.place(p.1).is_some();
            match runs.last_mut() {
                Some(run) if shown => run.push(p),
                Some(run) if !run.is_empty() => runs.push(Vec::new()),
                _ => {}
            }
        }
        if runs.len() > 1 && runs.last().is_some_and(Vec::is_empty) {
            runs.pop();
        }
        runs
    }
}

impl Figure for Lines {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Drawn<DB> {
        let ((x0, x1), (y0, y1)) = self.extent();
        // Small panels (a grid of charts) get smaller text and margins.
        let small = root.dim_in_pixel().0 < 450;
        let (caption, label, desc, legend) = if small { (14, 11, 12, 11) } else { (22, 15, 17, 14) };
        let mut chart = ChartBuilder::on(root)
            .caption(&self.title, (FONT, caption))
            .margin(if small { 6 } else { 12 })
            .x_label_area_size(if small { 34 } else { 45 })
            // Log labels carry their unit ("300 µs"): room for them beside the axis's name.
            .y_label_area_size(match (small, self.y_scale) {
                (true, Scale::Log(_)) => 58,
                (true, _) => 44,
                (false, Scale::Log(_)) => 78,
                (false, _) => 65,
            })
            .build_cartesian_2d(Axis::new(self.x_scale, (x0, x1)), Axis::new(self.y_scale, (y0, y1)))?;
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
        let (y0, y1) = (self.y_scale.value_at(y0), self.y_scale.value_at(y1));
        for (x, label) in &self.marks {
            let red = RGBColor(200, 40, 40);
            chart.draw_series(DashedLineSeries::new(vec![(*x, y0), (*x, y1)], 6, 4, red.stroke_width(2)))?;
            let style = (FONT, 14).into_font().color(&red).pos(Pos::new(HPos::Left, VPos::Top));
            chart.draw_series(std::iter::once(Text::new(format!(" {label}"), (*x, y1), style)))?;
        }
        for s in &self.series {
            let c = colour(s.colour);
            let style = if s.light { c.mix(0.55).stroke_width(1) } else { c.stroke_width(2) };
            let (dashed, line) = (s.dashed, s.line);
            let key = move |(x, y): (i32, i32)| -> DynElement<'static, DB, (i32, i32)> {
                if line {
                    let end = if dashed { x + 10 } else { x + 22 };
                    PathElement::new(vec![(x, y), (end, y)], style).into_dyn()
                } else {
                    Circle::new((x + 6, y), 4, style.color.filled()).into_dyn()
                }
            };
            let runs = self.runs(s);
            if line {
                for (k, run) in runs.iter().enumerate() {
                    let anno = if dashed {
                        chart.draw_series(DashedLineSeries::new(run.clone(), 8, 5, style))?
                    } else {
                        chart.draw_series(LineSeries::new(run.clone(), style))?
                    };
                    if k == 0 {
                        anno.label(&s.label).legend(key);
                    }
                }
            }
            if s.markers || !line {
                let anno = chart.draw_series(runs.iter().flatten().map(|&p| Circle::new(p, 4, style.color.filled())))?;
                if !line {
                    anno.label(&s.label).legend(key);
                }
            }
            if let Some(sd) = &s.sd {
                let bars = s.points.iter().zip(sd).filter(|(p, d)| p.1.is_finite() && d.is_finite());
                chart.draw_series(bars.map(|(&(x, y), &d)| ErrorBar::new_vertical(x, y - d, y, y + d, c.stroke_width(1), 8)))?;
            }
        }
        if self.series.iter().any(|s| !s.label.is_empty()) {
            chart
                .configure_series_labels()
                .position(self.legend.clone())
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

/// A chart over the workspace `b`, axes in `length_unit`, without grid lines.
type MapChart<'a, DB> = ChartContext<'a, DB, Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>>;

fn map_chart<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    caption: &str,
    size: u32,
    b: &cellmap::Rect,
    length_unit: &str,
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
        .x_desc(format!("x ({length_unit})"))
        .y_desc(format!("y ({length_unit})"))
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
    /// The axes' length unit (`m`, or `length units` for the paper's dimensionless flow).
    pub length_unit: &'static str,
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
            let mut chart = map_chart(area, name, 18, &b, self.length_unit)?;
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
    /// The axes' length unit.
    pub length_unit: &'static str,
}

impl Figure for Swarm<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Drawn<DB> {
        let b = self.map.bounds();
        let (plot, legend) = root.split_horizontally(root.dim_in_pixel().0.saturating_sub(150));
        let mut chart = map_chart(&plot, &format!("{}  (t = {:.1})", self.title, self.t), 20, &b, self.length_unit)?;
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

/// Viridis, from 9 anchors interpolated linearly: dark violet for low values, yellow for high;
/// perceptually even and readable in grey.
fn viridis(h: f64) -> RGBColor {
    const ANCHORS: [(f64, f64, f64); 9] = [
        (68.0, 1.0, 84.0),
        (71.0, 44.0, 122.0),
        (59.0, 81.0, 139.0),
        (44.0, 113.0, 142.0),
        (33.0, 144.0, 141.0),
        (39.0, 173.0, 129.0),
        (92.0, 200.0, 99.0),
        (170.0, 220.0, 50.0),
        (253.0, 231.0, 37.0),
    ];
    let t = h.clamp(0.0, 1.0) * (ANCHORS.len() - 1) as f64;
    let k = (t.floor() as usize).min(ANCHORS.len() - 2);
    let f = t - k as f64;
    let (a, b) = (ANCHORS[k], ANCHORS[k + 1]);
    let lerp = |p: f64, q: f64| (p + (q - p) * f).round() as u8;
    RGBColor(lerp(a.0, b.0), lerp(a.1, b.1), lerp(a.2, b.2))
}

/// A scalar field on a regular grid over the workspace, a shaded box around each node, with a
/// colour bar and the cell boundaries drawn over it: the paper's Fig. 1b and 12 (an FTLE
/// field). Neighbouring boxes of one row that get the same of 256 shades are drawn as one, so
/// the SVG stays small.
#[derive(Debug, Clone)]
pub struct HeatMap {
    pub title: String,
    /// The rectangle the grid spans; its first and last nodes lie on its edges.
    pub region: cellmap::Rect,
    pub nx: usize,
    pub ny: usize,
    /// `values[j * nx + i]` at node (i, j), rows from the bottom; a non-finite value is grey.
    pub values: Vec<f64>,
    /// Cell boundaries to draw over the field.
    pub map: Option<CellMap>,
    /// What the values are, beside the colour bar.
    pub value_desc: String,
    /// The axes' length unit.
    pub length_unit: &'static str,
}

/// The shades of a `HeatMap`, less one: fewer shades merge more boxes (the SVG of a 201 x 201
/// field is 2.5 MB with 64 against 3.2 MB with 256), and 64 steps of viridis show no bands.
const SHADES: f64 = 63.0;

impl Figure for HeatMap {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Drawn<DB> {
        let finite = || self.values.iter().copied().filter(|v| v.is_finite());
        let (lo, hi) = (finite().fold(f64::INFINITY, f64::min), finite().fold(f64::NEG_INFINITY, f64::max));
        let (lo, hi) = if lo.is_finite() { (lo, if hi > lo { hi } else { lo + 1e-12 }) } else { (0.0, 1.0) };
        let shade = |v: f64| -> Option<u8> { v.is_finite().then(|| (SHADES * (v - lo) / (hi - lo)).round().clamp(0.0, SHADES) as u8) };
        let colour_of = |s: Option<u8>| s.map_or(RGBColor(200, 200, 200), |s| viridis(f64::from(s) / SHADES));

        let (plot, bar) = root.split_horizontally(root.dim_in_pixel().0.saturating_sub(130));
        let b = &self.region;
        let mut chart = map_chart(&plot, &self.title, 20, b, self.length_unit)?;
        let (nx, ny) = (self.nx.max(2), self.ny.max(2));
        let (dx, dy) = (b.width() / (nx - 1) as f64, b.height() / (ny - 1) as f64);
        let edge = |a: f64, k: usize, d: f64, lo: f64, hi: f64| (a + (k as f64 - 0.5) * d).clamp(lo, hi);
        for (j, row) in self.values.chunks(self.nx.max(1)).enumerate().take(ny) {
            let (y0, y1) = (edge(b.y0, j, dy, b.y0, b.y1), edge(b.y0, j + 1, dy, b.y0, b.y1));
            let mut start = 0;
            while start < row.len() {
                let s = shade(row[start]);
                let mut end = start + 1;
                while end < row.len() && shade(row[end]) == s {
                    end += 1;
                }
                let (x0, x1) = (edge(b.x0, start, dx, b.x0, b.x1), edge(b.x0, end, dx, b.x0, b.x1));
                chart.draw_series(std::iter::once(Rectangle::new([(x0, y0), (x1, y1)], colour_of(s).filled())))?;
                start = end;
            }
        }
        if let Some(map) = &self.map {
            // A white line under a black one: visible on dark and light shades alike.
            for i in 0..map.len() {
                let (p0, p1) = rect(map, i);
                chart.draw_series(std::iter::once(Rectangle::new([p0, p1], WHITE.stroke_width(3))))?;
                chart.draw_series(std::iter::once(Rectangle::new([p0, p1], BLACK.stroke_width(1))))?;
            }
        }

        // The colour bar, its ends level with the map's.
        let mut key = ChartBuilder::on(&bar)
            .margin(10)
            .margin_top(38)
            .x_label_area_size(40)
            .right_y_label_area_size(70)
            .build_cartesian_2d(0.0..1.0, lo..hi)?;
        key.configure_mesh()
            .disable_mesh()
            .disable_x_axis()
            .y_desc(&self.value_desc)
            .y_labels(8)
            .label_style((FONT, 13))
            .axis_desc_style((FONT, 15))
            .draw()?;
        let steps = 128;
        key.draw_series((0..steps).map(|k| {
            let (a, z) = (f64::from(k) / f64::from(steps), f64::from(k + 1) / f64::from(steps));
            Rectangle::new([(0.0, lo + a * (hi - lo)), (1.0, lo + z * (hi - lo))], viridis(0.5 * (a + z)).filled())
        }))?;
        Ok(())
    }
}
