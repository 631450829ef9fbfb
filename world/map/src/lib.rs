//! The cell map: the workspace cut into cells along the flow's coherent structures, the cells'
//! adjacency graph (the paper's Section 2, graph G = (V, E)), and the desired distribution N-bar.
//!
//! This crate is what a robot is allowed to know about the world a priori: geometry only. It
//! deliberately holds no flow model, so the agent crate can depend on it without seeing the
//! flow (`cargo tree -p agent` shows no `world`). It lives under `world/` because the world owns
//! the map; the world re-exports it as `world::map`. `assign` is the optimal robot-to-cell
//! assignment the paper's centralised baseline plans with.

pub mod assign;
mod desired;
mod map;

pub use assign::{AssignError, assign};
pub use desired::{DesiredError, Pattern, check_counts, desired_counts, scale_counts};
pub use map::{Cell, CellId, CellMap, MapError, Point, Rect, Shape};
