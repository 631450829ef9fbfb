//! The chart of an FTLE field: a heat map with the cell boundaries over it (`ftle.png`,
//! `ftle.svg`), for `harness ftle` and the report's Case III figure.
//!
//! It draws a field it is given; computing one is `world::ftle`, its data files `crate::ftle`.

use std::path::{Path, PathBuf};

use world::ftle::FtleField;

use super::figure::{self, HeatMap};

/// `ftle.png` and `ftle.svg`: the field with the cell boundaries over it.
pub fn draw(
    field: &FtleField,
    map: cellmap::CellMap,
    name: &str,
    units: (&'static str, &'static str),
    dir: &Path,
) -> anyhow::Result<Vec<PathBuf>> {
    let r = field.region;
    // The map keeps the workspace's aspect ratio, within reason.
    let width = 640u32;
    let height = (f64::from(width) * r.height() / r.width()).clamp(240.0, 1200.0).round() as u32;
    let fig = HeatMap {
        title: format!("{name}: {} FTLE, t0 = {}, T = {}", field.direction.name(), field.t0, field.horizon),
        region: r,
        nx: field.nx,
        ny: field.ny,
        values: field.values.clone(),
        map: Some(map),
        value_desc: if units.1 == "s" { "FTLE (1/s)".into() } else { "FTLE (1 / time unit)".into() },
        length_unit: units.0,
    };
    figure::save(&fig, dir, "ftle", (width + 190, height + 110))
}
