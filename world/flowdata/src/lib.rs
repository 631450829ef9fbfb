//! Flow records as data. The readers turn files into the core's `world::gridded::GriddedFlow`
//! and know nothing of scenarios: `piv` (PIV text records, read and written), `netcdf` (CF
//! NetCDF, only with the cargo feature `netcdf`, which links the system libnetcdf) and `tank`
//! (the synthetic stand-in for the paper's tank record, and its files). `load` is the one
//! place above them: the scenario's `[flow.data]` table and the loader that picks the reader,
//! applies the table's options and caches a record per process.
//!
//! Everything here does I/O; nothing here is part of the pure core.

pub mod load;
#[cfg(feature = "netcdf")]
pub mod netcdf;
pub mod piv;
pub mod tank;

pub use load::{DataFormat, FlowData, NO_NETCDF};
