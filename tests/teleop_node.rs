//! The teleop node over a real Zenoh session, with no gamepad and with a recorded one.

#![allow(clippy::unwrap_used)]

use std::sync::{Arc, Mutex};
use std::time::Duration;

use handguide::clock::{Clock, WallClock};
use handguide::runtime::{NodeContext, shutdown_pair};
use handguide::teleop::evdev::{
    EV_ABS, EV_KEY, EV_SYN, GamepadSource, InputDevice, RawEvent, RecordedDevice, SYN_REPORT,
};
use handguide::teleop::{TeleopNodeConfig, run_teleop_node};
use handguide::zenoh_config::{free_loopback_port, loopback_config};
use handguide_protocol::codec;
use handguide_protocol::keys::KeySpace;
use handguide_protocol::msg::{CmdSource, CmdVel};

fn keys() -> KeySpace {
    KeySpace::new("hgteleop").unwrap()
}

/// No gamepad, ever.
struct Nothing;
impl GamepadSource for Nothing {
    fn open(&mut self) -> Option<(String, Box<dyn InputDevice>)> {
        None
    }
}

/// One recorded session, then nothing.
struct Once(Option<RecordedDevice>);
impl GamepadSource for Once {
    fn open(&mut self) -> Option<(String, Box<dyn InputDevice>)> {
        self.0
            .take()
            .map(|d| ("recorded".to_string(), Box::new(d) as Box<dyn InputDevice>))
    }
}

async fn run_with(source: impl GamepadSource, ms: u64) -> Vec<(u64, CmdVel)> {
    let clock = Arc::new(WallClock::new());
    let port = free_loopback_port().unwrap();
    let hub = zenoh::open(loopback_config(Some(port), &[]).unwrap())
        .await
        .unwrap();
    let session = zenoh::open(loopback_config(None, &[port]).unwrap())
        .await
        .unwrap();
    let log = Arc::new(Mutex::new(Vec::new()));
    let sub = hub
        .declare_subscriber(keys().cmd_vel(CmdSource::Teleop))
        .await
        .unwrap();
    let (l, c) = (log.clone(), clock.clone());
    tokio::spawn(async move {
        while let Ok(s) = sub.recv_async().await {
            if let Ok(cmd) = codec::decode::<CmdVel>(&s.payload().to_bytes()) {
                l.lock().unwrap().push((c.now_ns(), cmd));
            }
        }
    });
    // Let the subscription reach the node's session before it starts.
    tokio::time::sleep(Duration::from_millis(200)).await;
    let config = TeleopNodeConfig {
        namespace: keys().namespace().to_owned(),
        rescan_ms: 50,
        ..TeleopNodeConfig::default()
    };
    let (trigger, shutdown) = shutdown_pair();
    let ctx = NodeContext {
        clock: clock.clone(),
        shutdown,
    };
    let task =
        tokio::spawn(async move { run_teleop_node(config, session, source, ctx).await.unwrap() });
    tokio::time::sleep(Duration::from_millis(ms)).await;
    trigger.trigger();
    task.await.unwrap();
    log.lock().unwrap().clone()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn no_gamepad_publishes_nothing() {
    assert!(run_with(Nothing, 500).await.is_empty());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_recorded_gamepad_drives_while_enabled_and_stops_when_gone() {
    let ms = Duration::from_millis;
    let ev = RawEvent::new;
    let syn = ev(EV_SYN, SYN_REPORT, 0);
    let device = RecordedDevice::new(vec![
        // Sticks moved without the deadman: nothing.
        (ms(100), vec![ev(EV_ABS, 4, -32768), syn]),
        // Deadman pressed: full forward.
        (ms(200), vec![ev(EV_KEY, 0x136, 1), syn]),
        // 300 ms later the receiver is unplugged (the recording ends).
        (ms(300), vec![]),
    ]);
    let cmds = run_with(Once(Some(device)), 1200).await;
    assert!(!cmds.is_empty());
    let first = cmds.first().unwrap().0;
    let last = cmds.last().unwrap().0;
    let span_ms = (last - first) as f64 / 1e6;
    println!(
        "recorded gamepad: {} commands over {span_ms:.0} ms",
        cmds.len()
    );
    assert!(
        cmds.iter()
            .all(|(_, c)| (c.x_mps - 0.45).abs() < 1e-9 && c.y_mps == 0.0)
    );
    // ~300 ms at 50 Hz, then nothing once the device is gone.
    assert!((200.0..=400.0).contains(&span_ms), "{span_ms}");
    assert!((10..=22).contains(&cmds.len()), "{}", cmds.len());
}
