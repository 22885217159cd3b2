//! # handguide-control
//!
//! The pure control core of handguide: plain functions and structs over nalgebra types, with
//! no I/O, no clock and no middleware. The nodes wrap it, the simulator calls it directly and
//! the benchmarks measure it.
//!
//! - [`kinematics`]: modified-DH forward kinematics, geometric Jacobian.
//! - [`dynamics`]: gravity torques from link masses.
//! - [`impedance`]: the joint-space impedance law with gravity compensation.
//! - [`estimator`]: virtual-spring and exact force estimation (paper section II, docs/DESIGN.md §4).
//! - [`guidance`]: wrench to base velocity (eq. 9 corrected, admittance), limits, ICR zone.
//! - [`steering`]: AZIMUT-3 four-wheel steering, reorientation state machine, odometry.

pub mod dynamics;
pub mod estimator;
pub mod guidance;
pub mod impedance;
pub mod kinematics;
pub mod steering;
