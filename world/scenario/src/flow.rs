//! The scenario's `[flow]` table: which flow model, eq. (2)'s parameters, the gyre grid and
//! its cells, and for a record the `[flow.data]` table that `flowdata` loads.

use cellmap::Rect;
use serde::{Deserialize, Serialize};
use world::Gyres;

/// The scenario's `[flow]` table: eq. (2)'s parameters and the gyre grid. Defaults are Case I.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FlowConfig {
    /// The flow model: `multi-gyre` (eq. (2)) or `gridded` (a record, `[flow.data]`).
    pub kind: FlowKind,
    /// Velocity amplitude A. Default 0.5.
    #[serde(rename = "A")]
    pub a: f64,
    /// Gyre size s, in length units; the workspace is `[0, cols*s] x [0, rows*s]`. Default 20.
    pub s: f64,
    /// Dissipation mu, per time unit. Default 0.005.
    pub mu: f64,
    /// Amplitude eps of the separatrices' left-right oscillation, in length units. Default 0.
    pub eps: f64,
    /// Angular frequency omega of the oscillation, in radians per time unit. Default 0.
    pub omega: f64,
    /// Phase psi of the oscillation, in radians. Default 0.
    pub psi: f64,
    /// Gyre columns. Default 4.
    pub cols: u32,
    /// Gyre rows. Default 4.
    pub rows: u32,
    /// The cells of the `cols` x `rows` grid that are the workspace (numbered row by row from
    /// the bottom left), renumbered 0.. in that order; the rest of the flow is outside, where
    /// robots count in no cell (the paper's Case III keeps the tank's two centre cells).
    /// Default: every cell.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cells: Option<Vec<u32>>,
    /// `gridded` only: where the record comes from. `cols` x `rows` cells then tile its
    /// workspace, and the multi-gyre fields above are unused.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub data: Option<flowdata::FlowData>,
}

/// Which flow model a `[flow]` table describes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FlowKind {
    MultiGyre,
    Gridded,
}

impl Default for FlowConfig {
    fn default() -> FlowConfig {
        FlowConfig {
            kind: FlowKind::MultiGyre,
            a: 0.5,
            s: 20.0,
            mu: 0.005,
            eps: 0.0,
            omega: 0.0,
            psi: 0.0,
            cols: 4,
            rows: 4,
            cells: None,
            data: None,
        }
    }
}

impl FlowConfig {
    /// The workspace rectangle: the gyre grid's, or a gridded record's `workspace` (filled in
    /// from the record when the scenario is resolved).
    pub fn bounds(&self) -> Rect {
        match (&self.kind, self.data.as_ref().and_then(|d| d.workspace)) {
            (FlowKind::Gridded, Some([x0, y0, x1, y1])) => Rect { x0, y0, x1, y1 },
            _ => Rect { x0: 0.0, y0: 0.0, x1: f64::from(self.cols) * self.s, y1: f64::from(self.rows) * self.s },
        }
    }
}

impl FlowConfig {
    /// The multi-gyre parameters of this table (used when `kind = "multi-gyre"`).
    pub fn gyres(&self) -> Gyres {
        Gyres { a: self.a, s: self.s, mu: self.mu, eps: self.eps, omega: self.omega, psi: self.psi, cols: self.cols, rows: self.rows }
    }
}
