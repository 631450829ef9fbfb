//! End-to-end tests: the real `harness` binary, run as a user would.

mod bad_input;
mod docs;
mod faults;
mod ftle;
mod golden;
mod gridded;
#[cfg(feature = "multi-host")]
mod hosts;
mod in_process;
mod plot;
mod policy;
mod profile;
mod python;
mod record;
mod reproduce;
mod swarm;
mod sweep;
mod view;
