//! Pure digital twin of the paper's double-disk rotor: no I/O, no logging, no runtime crates.
//!
//! - [`config`]: model parameters (the paper's Table 1 plus stated choices), validation.
//! - [`beam`]: Timoshenko shaft element (6 DoF per node) and rigid disks.
//! - [`bearing`]: Jones-Harris angular-contact ball bearing, stiffness tabulated against speed.
//! - [`crack`]: breathing crack compliance (SIF integration), cracked element, closure-line table.
//! - [`rotor`]: assembly (shaft, disks, bearings, pedestals, coupling, damping), statics.
//! - [`modal`]: damped modes, whirl, Campbell diagram, critical speeds, unbalance response.
//! - [`scenario`]: simulator scenarios (speed profile, crack, interference, seed).
//! - [`sim`]: Newmark time integration with the breathing crack; the simulator sample source.
//! - `linalg`: the step's blocked kernels (banded and dense products, the Woodbury update).
//! - [`orbit`]: whirl-orbit geometry (turning number: inner loops).
//! - [`report`]: the summaries the `twin` commands print (statics, bearing curves, modes).

pub mod beam;
pub mod bearing;
pub mod config;
pub mod crack;
mod linalg;
pub mod modal;
pub mod orbit;
pub mod report;
pub mod rotor;
pub mod scenario;
pub mod sim;

#[cfg(test)]
mod tests_beam;
#[cfg(test)]
pub(crate) mod tests_sim;
