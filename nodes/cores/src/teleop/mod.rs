//! The teleop node's pure core: evdev events → gamepad state → the paper's F710 mapping
//! ([`f710::f710_twist`], the same function the simulator's gamepad operator drives
//! with: left stick x → yaw, right stick y → `ẋ`, right stick x → `ẏ`, 0.08 dead
//! zone rescaled, limits, zero unless the enable button is held).
//!
//! The node commands only while a gamepad is attached **and** its enable (deadman) button is
//! held: no gamepad, a gamepad gone, released enable, or events lost by the kernel
//! (`SYN_DROPPED`, until enable is pressed again) all mean *publish nothing*, never a held
//! old command. Publishing nothing hands the base back to the next source (the guide) within
//! the base's watchdog; publishing zeros would keep teleop, the highest priority, in charge.

mod event_loop;
pub use event_loop::{SIM_GAMEPAD_WINDOW, TeleopLoop};

pub mod f710;
pub mod input;

use handguide_control::guidance::Twist2;
use handguide_protocol::msg::ParamValue;
use handguide_protocol::robot::VelocityLimits;

use self::f710::{GamepadState, f710_twist};
use self::input::{EV_ABS, EV_KEY, EV_SYN, RawEvent, SYN_DROPPED, SYN_REPORT};
use crate::inbox::Counters;
use crate::params::{ParamError, Params, as_f64, check_range};

/// Which evdev codes are which F710 control, and the axes' raw range.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AxisMap {
    /// Left stick x (`ABS_X` = 0).
    pub left_x: u16,
    /// Right stick x (`ABS_RX` = 3 in XInput mode; `ABS_Z` = 2 in DirectInput).
    pub right_x: u16,
    /// Right stick y (`ABS_RY` = 4 in XInput mode; `ABS_RZ` = 5 in DirectInput).
    pub right_y: u16,
    /// The enable button (`BTN_TL` = 0x136, LB).
    pub enable_button: u16,
    /// Raw axis minimum (XInput: −32768; DirectInput: 0).
    pub axis_min: i32,
    /// Raw axis maximum (XInput: 32767; DirectInput: 255).
    pub axis_max: i32,
    /// evdev y axes grow downward; the mapping wants pushed-forward positive.
    pub invert_y: bool,
}

impl Default for AxisMap {
    /// The F710 with its switch on X (XInput, Linux `xpad` driver).
    fn default() -> Self {
        AxisMap {
            left_x: 0,
            right_x: 3,
            right_y: 4,
            enable_button: 0x136,
            axis_min: -32768,
            axis_max: 32767,
            invert_y: true,
        }
    }
}

impl AxisMap {
    /// A `[−1, 1]` axis position as the raw value a device would report (the inverse of
    /// [`AxisMap::normalise`] up to the raw resolution; out-of-range or non-finite positions
    /// are clamped, NaN reads as centre).
    pub fn raw(&self, v: f64) -> i32 {
        let (lo, hi) = (f64::from(self.axis_min), f64::from(self.axis_max));
        let v = if v.is_nan() { 0.0 } else { v.clamp(-1.0, 1.0) };
        ((v + 1.0) * 0.5 * (hi - lo) + lo).round().clamp(lo, hi) as i32
    }

    /// A raw axis value as `[−1, 1]`.
    pub fn normalise(&self, raw: i32) -> f64 {
        let (lo, hi) = (f64::from(self.axis_min), f64::from(self.axis_max));
        if hi <= lo {
            return 0.0;
        }
        (2.0 * (f64::from(raw) - lo) / (hi - lo) - 1.0).clamp(-1.0, 1.0)
    }
}

/// Events → [`GamepadState`], one consistent report (`SYN_REPORT`) at a time.
#[derive(Debug, Clone)]
pub struct GamepadDecoder {
    map: AxisMap,
    pending: GamepadState,
    state: GamepadState,
    /// Events were lost: enable stays off until it is pressed again.
    need_press: bool,
}

impl GamepadDecoder {
    /// A decoder with everything released.
    pub fn new(map: AxisMap) -> Self {
        GamepadDecoder {
            map,
            pending: GamepadState::RELEASED,
            state: GamepadState::RELEASED,
            need_press: false,
        }
    }

    /// The last complete report.
    pub fn state(&self) -> GamepadState {
        self.state
    }

    /// Takes one event; true when it completed a report.
    pub fn on_event(&mut self, e: RawEvent) -> bool {
        let m = self.map;
        match e.kind {
            EV_ABS => {
                let v = m.normalise(e.value);
                let y = if m.invert_y { -v } else { v };
                if e.code == m.left_x {
                    self.pending.axes[GamepadState::LEFT_X] = v;
                } else if e.code == m.right_x {
                    self.pending.axes[GamepadState::RIGHT_X] = v;
                } else if e.code == m.right_y {
                    self.pending.axes[GamepadState::RIGHT_Y] = y;
                }
            }
            EV_KEY if e.code == m.enable_button => {
                let pressed = e.value != 0;
                if e.value == 1 {
                    self.need_press = false;
                }
                self.pending.enable = pressed && !self.need_press;
            }
            EV_SYN if e.code == SYN_REPORT => {
                self.state = self.pending;
                return true;
            }
            EV_SYN if e.code == SYN_DROPPED => {
                // The kernel lost events: what we hold may be wrong. Release until a fresh
                // press (the axes re-sync on their next change).
                self.need_press = true;
                self.pending.enable = false;
                self.state.enable = false;
            }
            _ => {}
        }
        false
    }

    /// Everything released (device gone).
    pub fn release(&mut self) {
        self.pending = GamepadState::RELEASED;
        self.state = GamepadState::RELEASED;
        self.need_press = false;
    }
}

/// Gamepad → command logic of the teleop node.
#[derive(Debug, Clone)]
pub struct TeleopCore {
    decoder: GamepadDecoder,
    connected: bool,
    limits: VelocityLimits,
    robot_limits: VelocityLimits,
    idle_timeout_ns: Option<u64>,
    last_event_ns: u64,
    counters: Counters,
}

impl TeleopCore {
    /// A core with no gamepad, commanding at most `limits` (the robot's limits).
    pub fn new(map: AxisMap, limits: VelocityLimits, idle_timeout_ns: Option<u64>) -> Self {
        TeleopCore {
            decoder: GamepadDecoder::new(map),
            connected: false,
            limits,
            robot_limits: limits,
            idle_timeout_ns,
            last_event_ns: 0,
            counters: Counters::default(),
        }
    }

    /// The core's counters (`teleop.*`).
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// Whether a gamepad is attached.
    pub fn connected(&self) -> bool {
        self.connected
    }

    /// The gamepad's current state.
    pub fn gamepad(&self) -> GamepadState {
        self.decoder.state()
    }

    /// A gamepad was opened at `now_ns`: everything starts released.
    pub fn on_connected(&mut self, now_ns: u64) {
        self.decoder.release();
        self.connected = true;
        self.last_event_ns = now_ns;
        self.counters.incr("teleop.connects");
    }

    /// The gamepad is gone.
    pub fn on_disconnected(&mut self) {
        if self.connected {
            self.counters.incr("teleop.disconnects");
        }
        self.connected = false;
        self.decoder.release();
    }

    /// Events read at `now_ns`.
    pub fn on_events(&mut self, events: &[RawEvent], now_ns: u64) {
        self.last_event_ns = now_ns;
        for e in events {
            if e.kind == EV_SYN && e.code == SYN_DROPPED {
                self.counters.incr("teleop.events_dropped");
            }
            self.decoder.on_event(*e);
        }
    }

    /// The command to publish at `now_ns`, `None` to publish nothing.
    pub fn step(&mut self, now_ns: u64) -> Option<Twist2> {
        if !self.connected {
            return None;
        }
        let s = self.decoder.state();
        if !s.enable {
            return None;
        }
        if let Some(t) = self.idle_timeout_ns
            && now_ns.saturating_sub(self.last_event_ns) > t
        {
            self.counters.incr("teleop.idle_timeouts");
            self.decoder.release();
            return None;
        }
        Some(f710_twist(&s, &self.limits))
    }
}

impl Params for TeleopCore {
    fn param_names(&self) -> Vec<String> {
        vec![
            "teleop.max_linear_mps".into(),
            "teleop.max_angular_radps".into(),
        ]
    }

    fn get_param(&self, name: &str) -> Option<ParamValue> {
        match name {
            "teleop.max_linear_mps" => Some(ParamValue::F64(self.limits.max_linear_mps)),
            "teleop.max_angular_radps" => Some(ParamValue::F64(self.limits.max_angular_radps)),
            _ => None,
        }
    }

    fn set_param(&mut self, name: &str, value: &ParamValue) -> Result<(), ParamError> {
        let v = as_f64(name, value)?;
        match name {
            "teleop.max_linear_mps" => {
                self.limits.max_linear_mps =
                    check_range(name, v, 0.01, self.robot_limits.max_linear_mps)?
            }
            "teleop.max_angular_radps" => {
                self.limits.max_angular_radps =
                    check_range(name, v, 0.01, self.robot_limits.max_angular_radps)?
            }
            _ => return Err(ParamError::Unknown(name.to_owned())),
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn limits() -> VelocityLimits {
        VelocityLimits {
            max_linear_mps: 0.45,
            max_angular_radps: 0.5,
        }
    }

    fn abs(code: u16, v: i32) -> RawEvent {
        RawEvent::new(EV_ABS, code, v)
    }
    fn key(v: i32) -> RawEvent {
        RawEvent::new(EV_KEY, 0x136, v)
    }
    const SYN: RawEvent = RawEvent::new(EV_SYN, SYN_REPORT, 0);

    #[test]
    fn f710_mapping_from_recorded_events() {
        let mut c = TeleopCore::new(AxisMap::default(), limits(), None);
        assert_eq!(c.step(0), None, "no gamepad");
        c.on_connected(0);
        assert_eq!(c.step(0), None, "enable not held");
        // Right stick pushed fully forward (evdev y = −32768) without enable: nothing.
        c.on_events(&[abs(4, -32768), SYN], MS);
        assert_eq!(c.step(MS), None);
        c.on_events(&[key(1), SYN], 2 * MS);
        let t = c.step(2 * MS).unwrap();
        assert!(
            (t.x_mps - 0.45).abs() < 1e-9 && t.y_mps == 0.0 && t.yaw_radps == 0.0,
            "{t:?}"
        );
        // Right stick right → moves right (ẏ < 0); left stick left → turns left (θ̇ > 0).
        c.on_events(&[abs(4, 0), abs(3, 32767), abs(0, -32768), SYN], 3 * MS);
        let t = c.step(3 * MS).unwrap();
        assert!(
            t.x_mps.abs() < 1e-3 && (t.y_mps + 0.45).abs() < 1e-3,
            "{t:?}"
        );
        assert!((t.yaw_radps - 0.5).abs() < 1e-3, "{t:?}");
        // Within the dead zone: zero, but still commanded (deadman held).
        c.on_events(&[abs(3, 1000), abs(0, -1000), SYN], 4 * MS);
        assert_eq!(c.step(4 * MS), Some(Twist2::ZERO));
        // An event without its SYN_REPORT is not applied yet.
        c.on_events(&[abs(4, -32768)], 5 * MS);
        assert_eq!(c.step(5 * MS), Some(Twist2::ZERO));
        c.on_events(&[SYN], 5 * MS);
        assert!(c.step(5 * MS).unwrap().x_mps > 0.4);
        // Release: nothing.
        c.on_events(&[key(0), SYN], 6 * MS);
        assert_eq!(c.step(6 * MS), None);
    }

    #[test]
    fn lost_events_and_a_lost_gamepad_stop_commanding() {
        let mut c = TeleopCore::new(AxisMap::default(), limits(), Some(500 * MS));
        c.on_connected(0);
        c.on_events(&[key(1), abs(4, -32768), SYN], MS);
        assert!(c.step(MS).is_some());
        // SYN_DROPPED: released until a fresh press, even if a report follows.
        c.on_events(
            &[RawEvent::new(EV_SYN, SYN_DROPPED, 0), abs(4, -30000), SYN],
            2 * MS,
        );
        assert_eq!(c.step(2 * MS), None);
        c.on_events(&[key(1), SYN], 3 * MS);
        assert!(c.step(3 * MS).is_some());
        // No event for longer than the idle timeout: released.
        assert_eq!(c.step(504 * MS), None);
        assert_eq!(c.counters().get("teleop.idle_timeouts"), 1);
        // Gone: nothing, and a reconnect starts released.
        c.on_events(&[key(1), SYN], 600 * MS);
        assert!(c.step(600 * MS).is_some());
        c.on_disconnected();
        assert_eq!(c.step(601 * MS), None);
        c.on_connected(602 * MS);
        assert_eq!(c.step(602 * MS), None);
    }

    #[test]
    fn directinput_ranges_and_limits_parameters() {
        let map = AxisMap {
            right_y: 5,
            axis_min: 0,
            axis_max: 255,
            ..AxisMap::default()
        };
        assert_eq!(map.normalise(0), -1.0);
        assert_eq!(map.normalise(255), 1.0);
        let mut c = TeleopCore::new(map, limits(), None);
        c.on_connected(0);
        c.on_events(&[key(1), abs(5, 0), SYN], 0);
        assert!((c.step(0).unwrap().x_mps - 0.45).abs() < 1e-9);
        assert!(
            c.set_param("teleop.max_linear_mps", &ParamValue::F64(0.9))
                .is_err()
        );
        c.set_param("teleop.max_linear_mps", &ParamValue::F64(0.2))
            .unwrap();
        assert!((c.step(0).unwrap().x_mps - 0.2).abs() < 1e-9);
        assert!(c.set_param("teleop.nope", &ParamValue::F64(0.2)).is_err());
    }
}
