//! Linux evdev gamepads with nothing but `std`: find the device, read the raw `input_event`
//! structs from its character device, and hand them on as [`RawEvent`]s. No ioctl (the crate
//! forbids `unsafe`), no system library: the axis ranges come from the config instead of
//! `EVIOCGABS`, and the device is found through udev's `/dev/input/by-id/*-event-joystick`
//! links or the names in `/sys/class/input/event*/device/name`.

use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};

pub use handguide_cores::teleop::input::{
    EV_ABS, EV_KEY, EV_SYN, INPUT_EVENT_BYTES, RawEvent, SYN_DROPPED, SYN_REPORT,
};

/// A source of input events (a device file, a recording).
pub trait InputDevice: Send {
    /// Blocks until at least one event is there; an error means the device is gone.
    fn read_events(&mut self) -> std::io::Result<Vec<RawEvent>>;
}

/// Reads `input_event`s from any byte stream (`/dev/input/eventN`, a recorded file).
#[derive(Debug)]
pub struct EventReader<R> {
    inner: R,
}

impl<R: Read + Send> EventReader<R> {
    /// Wraps a stream.
    pub fn new(inner: R) -> Self {
        EventReader { inner }
    }
}

impl<R: Read + Send> InputDevice for EventReader<R> {
    fn read_events(&mut self) -> std::io::Result<Vec<RawEvent>> {
        let mut buf = [0u8; INPUT_EVENT_BYTES];
        // A device file returns whole events; read_exact also handles a plain file.
        self.inner.read_exact(&mut buf)?;
        Ok(vec![RawEvent::from_bytes(&buf)])
    }
}

/// Opens a gamepad when one is attached.
pub trait GamepadSource: Send + 'static {
    /// The device and a name for logs, or `None` if no gamepad is attached.
    fn open(&mut self) -> Option<(String, Box<dyn InputDevice>)>;
}

/// The evdev gamepad named in the config (`auto`: the first joystick udev knows, else the
/// first input device whose name matches).
#[derive(Debug, Clone)]
pub struct EvdevSource {
    /// `auto` or a device path.
    pub device: String,
    /// Substrings of device names accepted by `auto` when no by-id link exists.
    pub name_contains: Vec<String>,
}

impl EvdevSource {
    /// The device path to open now, if any.
    pub fn find(&self) -> Option<PathBuf> {
        if self.device != "auto" {
            let p = PathBuf::from(&self.device);
            return p.exists().then_some(p);
        }
        by_id_joystick(Path::new("/dev/input/by-id"))
            .or_else(|| by_sys_name(Path::new("/sys/class/input"), &self.name_contains))
    }
}

/// The first `*-event-joystick` entry of a by-id directory (sorted, for a stable choice).
pub fn by_id_joystick(dir: &Path) -> Option<PathBuf> {
    let mut found: Vec<PathBuf> = std::fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.ends_with("-event-joystick"))
        })
        .collect();
    found.sort();
    found.into_iter().next()
}

/// The first `eventN` under a `/sys/class/input`-like directory whose `device/name`
/// contains one of `names`, as `/dev/input/eventN`.
pub fn by_sys_name(dir: &Path, names: &[String]) -> Option<PathBuf> {
    let mut found: Vec<(u32, PathBuf)> = std::fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let file = e.file_name();
            let n: u32 = file.to_str()?.strip_prefix("event")?.parse().ok()?;
            let name = std::fs::read_to_string(e.path().join("device/name")).ok()?;
            names
                .iter()
                .any(|want| name.contains(want.as_str()))
                .then(|| (n, PathBuf::from(format!("/dev/input/event{n}"))))
        })
        .collect();
    found.sort();
    found.into_iter().next().map(|(_, p)| p)
}

impl GamepadSource for EvdevSource {
    fn open(&mut self) -> Option<(String, Box<dyn InputDevice>)> {
        let path = self.find()?;
        match File::open(&path) {
            Ok(f) => Some((
                path.display().to_string(),
                Box::new(EventReader::new(f)) as Box<dyn InputDevice>,
            )),
            Err(e) => {
                tracing::debug!(path = %path.display(), error = %e, "gamepad device not readable");
                None
            }
        }
    }
}

/// A recorded device: yields its events in batches, then reports itself gone.
#[derive(Debug, Clone)]
pub struct RecordedDevice {
    batches: std::collections::VecDeque<(std::time::Duration, Vec<RawEvent>)>,
}

impl RecordedDevice {
    /// Each batch is delivered after its delay; after the last, the device is gone.
    pub fn new(batches: Vec<(std::time::Duration, Vec<RawEvent>)>) -> Self {
        RecordedDevice {
            batches: batches.into(),
        }
    }
}

impl InputDevice for RecordedDevice {
    fn read_events(&mut self) -> std::io::Result<Vec<RawEvent>> {
        match self.batches.pop_front() {
            Some((delay, events)) => {
                std::thread::sleep(delay);
                Ok(events)
            }
            None => Err(std::io::Error::new(
                std::io::ErrorKind::NotConnected,
                "recording ended",
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn raw_events_round_trip_through_the_kernel_layout() {
        assert_eq!(
            INPUT_EVENT_BYTES,
            if cfg!(target_pointer_width = "64") {
                24
            } else {
                16
            }
        );
        let evs = [
            RawEvent::new(EV_ABS, 4, -32768),
            RawEvent::new(EV_KEY, 0x136, 1),
            RawEvent::new(EV_SYN, SYN_REPORT, 0),
        ];
        let bytes: Vec<u8> = evs.iter().flat_map(|e| e.to_bytes()).collect();
        let mut r = EventReader::new(&bytes[..]);
        for e in evs {
            assert_eq!(r.read_events().unwrap(), vec![e]);
        }
        assert!(r.read_events().is_err());
    }

    #[test]
    fn discovery_by_id_and_by_name() {
        let dir = std::env::temp_dir().join(format!("hg-evdev-{}", std::process::id()));
        let by_id = dir.join("by-id");
        std::fs::create_dir_all(&by_id).unwrap();
        assert_eq!(by_id_joystick(&by_id), None);
        std::fs::write(by_id.join("usb-Logitech_Gamepad_F710-event-kbd"), "").unwrap();
        std::fs::write(by_id.join("usb-Logitech_Gamepad_F710-event-joystick"), "").unwrap();
        assert!(
            by_id_joystick(&by_id)
                .unwrap()
                .ends_with("usb-Logitech_Gamepad_F710-event-joystick")
        );
        let sys = dir.join("sys");
        for (n, name) in [(3, "AT keyboard"), (7, "Logitech Gamepad F710")] {
            let d = sys.join(format!("event{n}/device"));
            std::fs::create_dir_all(&d).unwrap();
            std::fs::write(d.join("name"), format!("{name}\n")).unwrap();
        }
        let names = vec!["F710".to_string()];
        assert_eq!(
            by_sys_name(&sys, &names),
            Some(PathBuf::from("/dev/input/event7"))
        );
        assert_eq!(by_sys_name(&sys, &["Xbox".to_string()]), None);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
