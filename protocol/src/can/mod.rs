//! CAN: the classic frame type shared by every backend, bit timing, and (in submodules) the
//! frame layouts of IRL-1's joint and wheel modules.

mod frame;
pub mod timing;

pub use frame::{CanFrame, CanFrameError, CanId};
