//! Linux input events (`struct input_event`) as the kernel's evdev interface delivers them:
//! what a gamepad sends, whether it is a real device (the teleop node reads its character
//! device) or the simulator's gamepad operator (sent over `<ns>/sim/gamepad`).

/// `EV_SYN`.
pub const EV_SYN: u16 = 0x00;
/// `EV_KEY`.
pub const EV_KEY: u16 = 0x01;
/// `EV_ABS`.
pub const EV_ABS: u16 = 0x03;
/// `SYN_REPORT`: the end of one consistent report.
pub const SYN_REPORT: u16 = 0;
/// `SYN_DROPPED`: the kernel's buffer overflowed; events were lost.
pub const SYN_DROPPED: u16 = 3;

/// Size of `struct input_event` on this target: a `timeval` (two `long`s), `u16` type,
/// `u16` code, `i32` value.
pub const INPUT_EVENT_BYTES: usize = 2 * std::mem::size_of::<usize>() + 8;

/// One evdev event (the timestamp is not used: the node stamps with its own clock).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RawEvent {
    /// `EV_*`.
    pub kind: u16,
    /// `ABS_*`, `BTN_*`, `SYN_*`.
    pub code: u16,
    /// Axis position, 1/0 for a button press/release.
    pub value: i32,
}

impl RawEvent {
    /// An event.
    pub const fn new(kind: u16, code: u16, value: i32) -> Self {
        RawEvent { kind, code, value }
    }

    /// Reads one `input_event` in native byte order.
    pub fn from_bytes(b: &[u8; INPUT_EVENT_BYTES]) -> Self {
        let o = INPUT_EVENT_BYTES - 8;
        RawEvent {
            kind: u16::from_ne_bytes([b[o], b[o + 1]]),
            code: u16::from_ne_bytes([b[o + 2], b[o + 3]]),
            value: i32::from_ne_bytes([b[o + 4], b[o + 5], b[o + 6], b[o + 7]]),
        }
    }

    /// The `input_event` bytes (zero timestamp), for recordings and tests.
    pub fn to_bytes(self) -> [u8; INPUT_EVENT_BYTES] {
        let mut b = [0u8; INPUT_EVENT_BYTES];
        let o = INPUT_EVENT_BYTES - 8;
        b[o..o + 2].copy_from_slice(&self.kind.to_ne_bytes());
        b[o + 2..o + 4].copy_from_slice(&self.code.to_ne_bytes());
        b[o + 4..o + 8].copy_from_slice(&self.value.to_ne_bytes());
        b
    }
}
