use super::*;

fn frame(id: u16, data: &[u8]) -> CanFrame {
    CanFrame::new(CanId::new(id).unwrap(), data).unwrap()
}

fn bus_with(config: BusConfig, names: &[&str]) -> (CanBus, Vec<NodeId>) {
    let mut bus = CanBus::new(config).unwrap();
    let ids = names.iter().map(|n| bus.attach(*n).unwrap()).collect();
    (bus, ids)
}

fn ns(bits: u32) -> u64 {
    timing::bits_to_ns(bits, 1_000_000)
}

#[test]
fn single_frame_lasts_frame_bits_over_bitrate() {
    for bitrate in [1_000_000, 500_000, 125_000] {
        let config = BusConfig {
            bitrate_bps: bitrate,
            ..BusConfig::default()
        };
        let (mut bus, n) = bus_with(config, &["a", "b", "c"]);
        let f = frame(0x123, &[0xDE, 0xAD, 0xBE, 0xEF, 0, 0, 0, 0]);
        let bits = timing::frame_bits(&f);
        bus.transmit(n[0], f, 5_000).unwrap();
        bus.advance_to(1_000_000_000);
        let expected_end = 5_000 + timing::bits_to_ns(bits, bitrate);
        for rx in [n[1], n[2]] {
            let got = bus.recv(rx).unwrap();
            assert_eq!(got.frame, f);
            assert_eq!(got.source, n[0]);
            assert_eq!(got.start_ns, 5_000);
            assert_eq!(got.end_ns, expected_end);
            assert_eq!(got.end_ns - got.start_ns, bus.frame_duration_ns(&f));
            assert_eq!(bus.recv(rx), None);
        }
        assert_eq!(bus.recv(n[0]), None, "no loopback to the sender");
        let s = bus.stats();
        assert_eq!((s.frames, s.bits), (1, u64::from(bits)));
        assert_eq!(s.busy_ns, timing::bits_to_ns(bits, bitrate));
        assert_eq!(s.max_queue_latency_ns, timing::bits_to_ns(bits, bitrate));
    }
    // At 1 Mbps one bit is 1 us: the 8-byte frame is between 111 and 135 us.
    let f = frame(0x123, &[0xDE, 0xAD, 0xBE, 0xEF, 0, 0, 0, 0]);
    assert!((111_000..=135_000).contains(&ns(timing::frame_bits(&f))));
}

#[test]
fn delivery_waits_for_the_end_of_the_frame() {
    let (mut bus, n) = bus_with(BusConfig::default(), &["a", "b"]);
    let f = frame(0x10, &[1, 2]);
    let end = ns(timing::frame_bits(&f));
    bus.transmit(n[0], f, 0).unwrap();
    assert_eq!(bus.next_event_ns(), Some(0));
    bus.advance_to(end - 1);
    assert_eq!(bus.rx_pending(n[1]), 0);
    assert_eq!(bus.next_event_ns(), Some(end));
    let half = bus.stats();
    assert_eq!(
        half.busy_ns,
        end - 1,
        "a frame in progress counts up to now"
    );
    bus.advance_to(end);
    assert_eq!(bus.recv(n[1]).map(|s| s.end_ns), Some(end));
    assert_eq!(bus.next_event_ns(), None);
}

#[test]
fn lowest_id_wins_under_contention() {
    let (mut bus, n) = bus_with(BusConfig::default(), &["a", "b", "c", "d", "e", "rx"]);
    let ids = [0x300, 0x100, 0x200, 0x050];
    for (node, id) in n.iter().zip(ids) {
        bus.transmit(*node, frame(id, &[id as u8; 8]), 0).unwrap();
    }
    // Node e queues 0x080 while the first frame is on the wire: it beats the waiting
    // 0x100, 0x200 and 0x300 at the next idle instant.
    let first_bits = timing::frame_bits(&frame(0x050, &[0x50; 8]));
    bus.advance_to(10_000);
    bus.transmit(n[4], frame(0x080, &[0x80; 8]), 10_000)
        .unwrap();
    bus.advance_to(10_000_000);
    let got = bus.drain(n[5]);
    let order: Vec<u16> = got.iter().map(|s| s.frame.id().raw()).collect();
    assert_eq!(order, [0x050, 0x080, 0x100, 0x200, 0x300]);
    // Back to back: each starts when the previous ended, each lasts its own frame_bits.
    assert_eq!(got[0].start_ns, 0);
    assert_eq!(got[0].end_ns, ns(first_bits));
    for pair in got.windows(2) {
        assert_eq!(pair[1].start_ns, pair[0].end_ns);
    }
    for s in &got {
        assert_eq!(s.end_ns - s.start_ns, ns(timing::frame_bits(&s.frame)));
    }
    let stats = bus.stats();
    assert_eq!(stats.frames, 5);
    assert_eq!(
        stats.max_queue_latency_ns, got[4].end_ns,
        "0x300 waited from 0"
    );
    assert_eq!(stats.arbitration_ties, 0);
}

#[test]
fn a_frame_queued_at_the_idle_instant_joins_the_arbitration() {
    let (mut bus, n) = bus_with(BusConfig::default(), &["a", "b", "rx"]);
    let first = frame(0x400, &[0; 2]);
    let end = ns(timing::frame_bits(&first));
    bus.transmit(n[0], first, 0).unwrap();
    bus.transmit(n[0], frame(0x300, &[0; 2]), end).unwrap();
    bus.advance_to(end);
    bus.transmit(n[1], frame(0x200, &[0; 2]), end).unwrap();
    bus.advance_to(u64::MAX / 2);
    let order: Vec<u16> = bus.drain(n[2]).iter().map(|s| s.frame.id().raw()).collect();
    assert_eq!(order, [0x400, 0x200, 0x300]);
}

#[test]
fn fifo_node_sends_in_queue_order_priority_node_by_id() {
    for (policy, expected) in [
        (TxQueuePolicy::Fifo, [0x300, 0x100, 0x200]),
        (TxQueuePolicy::LowestIdFirst, [0x100, 0x200, 0x300]),
    ] {
        let mut bus = CanBus::default();
        let tx = bus.attach_with("tx", policy).unwrap();
        let rx = bus.attach("rx").unwrap();
        for id in [0x300, 0x100, 0x200] {
            bus.transmit(tx, frame(id, &[1]), 0).unwrap();
        }
        bus.advance_to(1_000_000);
        let order: Vec<u16> = bus.drain(rx).iter().map(|s| s.frame.id().raw()).collect();
        assert_eq!(order, expected, "{policy:?}");
    }
}

#[test]
fn frames_stamped_in_the_future_wait_and_late_ones_are_clamped() {
    let (mut bus, n) = bus_with(BusConfig::default(), &["a", "b"]);
    bus.transmit(n[0], frame(1, &[]), 50_000).unwrap();
    bus.advance_to(40_000);
    assert_eq!(bus.next_event_ns(), Some(50_000));
    bus.transmit(n[0], frame(2, &[]), 10_000).unwrap(); // in the past: queued at 40 us
    bus.advance_to(1_000_000);
    let got = bus.drain(n[1]);
    assert_eq!(got[0].frame.id().raw(), 2);
    assert_eq!(got[0].start_ns, 40_000);
    assert_eq!(got[1].start_ns, 50_000.max(got[0].end_ns));
    assert_eq!(bus.node_stats(n[0]).unwrap().late_submissions, 1);
}

#[test]
fn step_runs_one_attempt_at_a_time() {
    let (mut bus, n) = bus_with(BusConfig::default(), &["a", "b"]);
    assert_eq!(bus.step(), None);
    let (f1, f2) = (frame(1, &[1]), frame(2, &[2]));
    bus.transmit(n[0], f1, 1_000).unwrap();
    bus.transmit(n[0], f2, 1_000).unwrap();
    let e1 = bus.step().unwrap();
    assert_eq!(e1, 1_000 + ns(timing::frame_bits(&f1)));
    assert_eq!(bus.rx_pending(n[1]), 1);
    let e2 = bus.step().unwrap();
    assert_eq!(e2, e1 + ns(timing::frame_bits(&f2)));
    assert_eq!(bus.step(), None);
}

/// A periodic stream: node, frame, period.
struct Stream {
    node: NodeId,
    frame: CanFrame,
    period_ns: u64,
}

/// Releases every stream's frames at multiples of its period (plus `phase`) up to
/// `duration_ns`, running the bus in between.
fn run_periodic(bus: &mut CanBus, streams: &[Stream], duration_ns: u64) {
    let mut releases: Vec<(u64, usize)> = streams
        .iter()
        .enumerate()
        .flat_map(|(i, s)| (0..duration_ns / s.period_ns).map(move |k| (k * s.period_ns, i)))
        .collect();
    releases.sort();
    for (t, i) in releases {
        bus.advance_to(t);
        bus.transmit(streams[i].node, streams[i].frame, t).unwrap();
        for n in bus.node_ids().collect::<Vec<_>>() {
            bus.drain(n);
        }
    }
    bus.advance_to(duration_ns);
}

#[test]
fn measured_load_matches_the_analytic_schedule_within_one_percent() {
    let mut bus = CanBus::default();
    let mut streams = Vec::new();
    let mut analytic = 0.0;
    let mut add = |bus: &mut CanBus, name: String, id: u16, len: usize, period_ns: u64| {
        let node = bus.attach(name).unwrap();
        let data: Vec<u8> = (0..len)
            .map(|k| (id as u8).wrapping_mul(k as u8 + 7))
            .collect();
        let f = frame(id, &data);
        analytic += 1e9 / period_ns as f64 * f64::from(timing::frame_bits(&f)) / 1e6;
        streams.push(Stream {
            node,
            frame: f,
            period_ns,
        });
    };
    for j in 0..8u16 {
        add(&mut bus, format!("joint{j}"), 0x100 + j, 8, 2_000_000); // 500 Hz feedback
    }
    for w in 0..4u16 {
        add(&mut bus, format!("wheel{w}"), 0x180 + w, 6, 4_000_000); // 250 Hz
    }
    for h in 0..12u16 {
        add(&mut bus, format!("hb{h}"), 0x700 + h, 1, 100_000_000); // 10 Hz heartbeats
    }
    let duration = 1_000_000_000;
    run_periodic(&mut bus, &streams, duration);
    let s = bus.stats();
    assert!((0.4..0.8).contains(&analytic), "schedule load {analytic}");
    eprintln!(
        "schedule: analytic {analytic:.5}, run {:.5}, window {:.5}, max latency {} ns",
        s.load_run, s.load_window, s.max_queue_latency_ns
    );
    let rel = (s.load_run - analytic).abs() / analytic;
    assert!(rel < 0.01, "run load {} vs analytic {analytic}", s.load_run);
    let rel_w = (s.load_window - analytic).abs() / analytic;
    assert!(rel_w < 0.01, "window load {} vs {analytic}", s.load_window);
    // Bits per node agree exactly with what was scheduled and sent.
    for st in &streams {
        let ns = bus.node_stats(st.node).unwrap();
        assert_eq!(
            ns.bits_sent,
            ns.frames_sent * u64::from(timing::frame_bits(&st.frame))
        );
    }
    assert_eq!(s.bits, s.nodes.iter().map(|n| n.bits_sent).sum::<u64>());
    assert_eq!(s.frames, 8 * 500 + 4 * 250 + 12 * 10);
    // All released together at t = 0: the last heartbeat waited for the whole burst.
    assert!(s.max_queue_latency_ns > 8 * 111_000);
}

#[test]
fn error_frame_costs_partial_frame_plus_error_frame_then_retransmits() {
    let config = BusConfig {
        record_events: true,
        ..BusConfig::default()
    };
    let (mut bus, n) = bus_with(config, &["a", "b"]);
    let f = frame(0x42, &[9; 8]);
    let bits = timing::frame_bits(&f);
    bus.inject_errors(n[0], 1).unwrap();
    bus.transmit(n[0], f, 0).unwrap();
    bus.advance_to(1_000_000);
    let events = bus.take_events();
    let BusEvent::ErrorFrame {
        bits: err_bits,
        end_ns: err_end,
        tec,
        ..
    } = events[0]
    else {
        panic!("expected an error frame first, got {events:?}");
    };
    let min = 1 + ERROR_FRAME_MIN_BITS + INTERMISSION_BITS;
    let max = bits - INTERMISSION_BITS + ERROR_FRAME_MAX_BITS + INTERMISSION_BITS;
    assert!(
        (min..=max).contains(&err_bits),
        "{err_bits} not in {min}..={max}"
    );
    assert_eq!(err_end, ns(err_bits));
    assert_eq!(tec, 8);
    let got = bus.drain(n[1]);
    assert_eq!(got.len(), 1, "delivered exactly once");
    assert_eq!(
        got[0].start_ns, err_end,
        "retransmitted at the next idle instant"
    );
    assert_eq!(got[0].end_ns, err_end + ns(bits));
    let s = bus.stats();
    assert_eq!((s.error_frames, s.error_bits), (1, u64::from(err_bits)));
    assert_eq!(s.busy_ns, ns(err_bits + bits));
    let a = bus.node_stats(n[0]).unwrap();
    assert_eq!((a.tx_errors, a.tec, a.frames_sent), (1, 7, 1), "+8 then -1");
    assert_eq!(a.max_queue_latency_ns, err_end + ns(bits));
    let b = bus.node_stats(n[1]).unwrap();
    assert_eq!(b.rec, 0, "+1 for the error frame, -1 for the good frame");
}

#[test]
fn repeated_errors_drive_tec_to_error_passive_then_bus_off() {
    let config = BusConfig {
        record_events: true,
        ..BusConfig::default()
    };
    let (mut bus, n) = bus_with(config, &["bad", "good"]);
    bus.inject_errors(n[0], 1_000).unwrap();
    bus.transmit(n[0], frame(0x10, &[0; 8]), 0).unwrap();
    bus.transmit(n[0], frame(0x11, &[0; 8]), 0).unwrap();
    bus.advance_to(1_000_000_000);
    let events = bus.take_events();
    let errors = events
        .iter()
        .filter(|e| matches!(e, BusEvent::ErrorFrame { .. }))
        .count();
    assert_eq!(errors, 32, "256 / 8 errors to bus-off");
    let states: Vec<(ErrorState, u16)> = events
        .iter()
        .scan(0u16, |tec, e| {
            if let BusEvent::ErrorFrame { tec: t, .. } = e {
                *tec = *t;
            }
            Some((e, *tec))
        })
        .filter_map(|(e, tec)| match e {
            BusEvent::StateChanged { node, state, .. } if *node == n[0] => Some((*state, tec)),
            _ => None,
        })
        .collect();
    assert_eq!(
        states,
        [(ErrorState::ErrorPassive, 128), (ErrorState::BusOff, 256)]
    );
    let bad = bus.node_stats(n[0]).unwrap();
    assert_eq!((bad.tec, bad.tx_errors, bad.frames_sent), (256, 32, 0));
    assert_eq!((bad.bus_off_count, bad.frames_discarded), (1, 2));
    assert_eq!(bus.tx_pending(n[0]), 0);
    assert_eq!(
        bus.transmit(n[0], frame(0x10, &[]), bus.now_ns()),
        Err(BusError::BusOff("bad".into()))
    );
    // The receiver saw 32 error frames: REC 32, still error-active.
    let good = bus.node_stats(n[1]).unwrap();
    assert_eq!((good.rec, good.state), (32, ErrorState::ErrorActive));
    // Bus-off node receives nothing; after a reset it is back.
    let t = bus.now_ns();
    bus.transmit(n[1], frame(0x20, &[]), t).unwrap();
    bus.advance_to(t + 1_000_000);
    assert_eq!(bus.rx_pending(n[0]), 0);
    bus.reset_node(n[0]).unwrap();
    assert_eq!(bus.error_state(n[0]), Ok(ErrorState::ErrorActive));
    let t = bus.now_ns();
    bus.transmit(n[0], frame(0x10, &[1]), t).unwrap();
    bus.transmit(n[1], frame(0x20, &[2]), t).unwrap();
    bus.advance_to(t + 1_000_000);
    assert_eq!(bus.rx_pending(n[0]), 1);
    assert_eq!(bus.recv(n[1]).map(|s| s.frame.id().raw()), Some(0x10));
}

#[test]
fn error_passive_node_suspends_after_transmitting() {
    let (mut bus, n) = bus_with(BusConfig::default(), &["passive", "active", "rx"]);
    // 17 errors and one success: TEC 17 * 8 - 1 = 135, error-passive.
    bus.inject_errors(n[0], 17).unwrap();
    bus.transmit(n[0], frame(0x01, &[0; 8]), 0).unwrap();
    bus.advance_to(100_000_000);
    assert_eq!(bus.error_state(n[0]), Ok(ErrorState::ErrorPassive));
    bus.drain(n[2]);
    // Both queue at once; the passive node's 0x01 wins, then it must wait 8 bits, so the
    // active node's 0x300 goes before the passive node's second frame 0x02.
    let t = bus.now_ns();
    bus.transmit(n[0], frame(0x01, &[1]), t).unwrap();
    bus.transmit(n[0], frame(0x02, &[2]), t).unwrap();
    bus.transmit(n[1], frame(0x300, &[3]), t).unwrap();
    bus.advance_to(t + 10_000_000);
    let order: Vec<u16> = bus.drain(n[2]).iter().map(|s| s.frame.id().raw()).collect();
    assert_eq!(order, [0x01, 0x300, 0x02]);
}

#[test]
fn equal_identifiers_tie_and_the_node_attached_first_goes_first() {
    let (mut bus, n) = bus_with(BusConfig::default(), &["a", "b", "c", "rx"]);
    // b and c offer the same identifier, a a higher one, all at once.
    bus.transmit(n[0], frame(0x300, &[0]), 0).unwrap();
    bus.transmit(n[2], frame(0x100, &[2]), 0).unwrap();
    bus.transmit(n[1], frame(0x100, &[1]), 0).unwrap();
    bus.advance_to(10_000_000);
    let got = bus.drain(n[3]);
    let order: Vec<(u16, NodeId)> = got.iter().map(|s| (s.frame.id().raw(), s.source)).collect();
    assert_eq!(order, [(0x100, n[1]), (0x100, n[2]), (0x300, n[0])]);
    // The first arbitration had two offers of 0x100; the second one offer of it.
    assert_eq!(bus.stats().arbitration_ties, 1);
}

#[test]
fn a_reset_node_offers_its_waiting_frames_at_once() {
    let (mut bus, n) = bus_with(BusConfig::default(), &["passive", "rx"]);
    // Error-passive after 17 errors and one success, then suspended for 8 bits after each
    // frame it sends.
    bus.inject_errors(n[0], 17).unwrap();
    bus.transmit(n[0], frame(0x01, &[0; 8]), 0).unwrap();
    bus.advance_to(100_000_000);
    bus.drain(n[1]);
    let t = bus.now_ns();
    let (a, b) = (frame(0x01, &[1]), frame(0x02, &[2]));
    bus.transmit(n[0], a, t).unwrap();
    bus.transmit(n[0], b, t).unwrap();
    let a_end = t + bus.frame_duration_ns(&a);
    // Into the suspension after `a`: `b` waits.
    bus.advance_to(a_end + ns(SUSPEND_TRANSMISSION_BITS) / 2);
    assert_eq!(bus.tx_pending(n[0]), 1);
    assert_eq!(
        bus.next_event_ns(),
        Some(a_end + ns(SUSPEND_TRANSMISSION_BITS))
    );
    // A reset lifts the suspension: `b` has been ready since `a` ended, so running the bus
    // to the present puts it on the wire from then, although the present was run already.
    bus.reset_node(n[0]).unwrap();
    let now = bus.now_ns();
    bus.advance_to(now);
    let b_end = a_end + bus.frame_duration_ns(&b);
    assert_eq!(bus.next_event_ns(), Some(b_end));
    bus.advance_to(b_end);
    let got = bus.drain(n[1]);
    assert_eq!(
        got.iter()
            .map(|s| (s.start_ns, s.end_ns))
            .collect::<Vec<_>>(),
        [(t, a_end), (a_end, b_end)]
    );
}

#[test]
fn forced_bus_off_and_silent_nodes() {
    let (mut bus, n) = bus_with(BusConfig::default(), &["a", "b", "c"]);
    bus.force_bus_off(n[1]).unwrap();
    bus.set_silent(n[2], true).unwrap();
    assert!(matches!(
        bus.transmit(n[1], frame(1, &[]), 0),
        Err(BusError::BusOff(_))
    ));
    bus.transmit(n[2], frame(2, &[]), 0).unwrap(); // accepted, swallowed
    bus.transmit(n[0], frame(3, &[]), 0).unwrap();
    bus.advance_to(1_000_000);
    assert_eq!(bus.rx_pending(n[1]), 0, "bus-off receives nothing");
    assert_eq!(bus.recv(n[2]).map(|s| s.frame.id().raw()), Some(3));
    assert_eq!(bus.rx_pending(n[0]), 0, "the silent node sent nothing");
    assert_eq!(bus.node_stats(n[2]).unwrap().frames_suppressed, 1);
    assert_eq!(bus.stats().frames, 1);
    bus.set_silent(n[2], false).unwrap();
    bus.reset_node(n[1]).unwrap();
    bus.transmit(n[2], frame(2, &[]), 1_000_000).unwrap();
    bus.advance_to(2_000_000);
    assert_eq!(bus.rx_pending(n[0]), 1);
    assert_eq!(bus.rx_pending(n[1]), 1);
}

#[test]
fn unknown_nodes_duplicate_names_and_full_queues_are_errors() {
    let config = BusConfig {
        tx_queue_capacity: 2,
        rx_queue_capacity: 1,
        ..BusConfig::default()
    };
    let (mut bus, n) = bus_with(config, &["a", "b"]);
    assert_eq!(bus.attach("a"), Err(BusError::DuplicateName("a".into())));
    assert_eq!(
        bus.transmit(NodeId(9), frame(1, &[]), 0),
        Err(BusError::UnknownNode(NodeId(9)))
    );
    assert_eq!(bus.recv(NodeId(9)), None);
    bus.transmit(n[0], frame(1, &[]), 0).unwrap();
    bus.transmit(n[0], frame(2, &[]), 0).unwrap();
    assert!(matches!(
        bus.transmit(n[0], frame(3, &[]), 0),
        Err(BusError::TxQueueFull { capacity: 2, .. })
    ));
    bus.advance_to(1_000_000);
    let b = bus.node_stats(n[1]).unwrap();
    assert_eq!((b.frames_received, b.rx_overflows), (1, 1));
    assert_eq!(bus.node_id("b"), Some(n[1]));
    assert_eq!(bus.node_name(n[0]), Some("a"));
}

#[test]
fn bad_configuration_names_the_field() {
    let mut config = BusConfig::default();
    config.faults.drop_probability = 1.5;
    let e = CanBus::new(config).unwrap_err();
    assert_eq!(e.field, "faults.drop_probability");
    let e = CanBus::new(BusConfig {
        bitrate_bps: 0,
        ..BusConfig::default()
    })
    .unwrap_err();
    assert_eq!(e.field, "bitrate_bps");
    let mut bus = CanBus::default();
    let e = bus
        .set_faults(FaultConfig {
            drop_probability: 0.0,
            error_probability: f64::NAN,
        })
        .unwrap_err();
    assert_eq!(e.field, "faults.error_probability");
}

/// Sends `count` frames from one node to another, one every 200 us; returns the bus and
/// what the receiver got.
fn faulty_run(seed: u64, faults: FaultConfig, count: u64) -> (CanBus, Vec<StampedFrame>) {
    let config = BusConfig {
        seed,
        faults,
        record_events: true,
        ..BusConfig::default()
    };
    let (mut bus, n) = bus_with(config, &["tx", "rx"]);
    let mut received = Vec::new();
    for k in 0..count {
        let t = k * 200_000;
        bus.advance_to(t);
        received.extend(bus.drain(n[1]));
        bus.transmit(n[0], frame(0x100 + (k % 16) as u16, &k.to_le_bytes()), t)
            .unwrap();
        if bus.error_state(n[0]) == Ok(ErrorState::BusOff) {
            bus.reset_node(n[0]).unwrap();
        }
    }
    bus.advance_to(count * 200_000 + 1_000_000);
    received.extend(bus.drain(n[1]));
    (bus, received)
}

#[test]
fn seeded_drop_rate_is_near_the_configured_fraction() {
    let p = 0.1;
    let count = 20_000;
    let faults = FaultConfig {
        drop_probability: p,
        error_probability: 0.0,
    };
    let (bus, received) = faulty_run(7, faults, count);
    let s = bus.stats();
    assert_eq!(s.frames, count, "the sender believes it sent every frame");
    let dropped = s.frames_dropped as f64;
    let sigma = (count as f64 * p * (1.0 - p)).sqrt();
    assert!(
        (dropped - count as f64 * p).abs() < 4.0 * sigma,
        "dropped {dropped} of {count}, expected {} ± {}",
        count as f64 * p,
        4.0 * sigma
    );
    assert_eq!(received.len() as u64, count - s.frames_dropped);
    assert_eq!(s.nodes[1].frames_received, received.len() as u64);
    assert_eq!(s.nodes[0].frames_dropped, s.frames_dropped);
}

#[test]
fn same_seed_same_trace_other_seed_other_trace() {
    let faults = FaultConfig {
        drop_probability: 0.05,
        error_probability: 0.05,
    };
    let (mut a, ra) = faulty_run(42, faults, 3_000);
    let (mut b, rb) = faulty_run(42, faults, 3_000);
    let (mut c, _) = faulty_run(43, faults, 3_000);
    let (ea, eb, ec) = (a.take_events(), b.take_events(), c.take_events());
    assert!(ea.len() > 3_000);
    assert_eq!(ea, eb);
    assert_ne!(ea, ec);
    let (sa, sb) = (a.stats(), b.stats());
    assert_eq!(sa, sb);
    assert_eq!(ra, rb);
    // Error frames near the configured rate of attempts; every frame eventually went out.
    let attempts = (sa.frames + sa.error_frames) as f64;
    let rate = sa.error_frames as f64 / attempts;
    assert!((rate - 0.05).abs() < 0.02, "error rate {rate}");
    assert_eq!(sa.frames, 3_000);
}

#[test]
fn stats_serialise() {
    let (mut bus, n) = bus_with(BusConfig::default(), &["a", "b"]);
    bus.transmit(n[0], frame(1, &[1]), 0).unwrap();
    bus.advance_to(1_000_000);
    let text = toml::to_string(&bus.stats()).unwrap();
    assert!(text.contains("frames = 1"), "{text}");
    let config: BusConfig =
        toml::from_str("bitrate_bps = 500000\n[faults]\ndrop_probability = 0.1\n").unwrap();
    assert_eq!(config.bitrate_bps, 500_000);
    assert_eq!(config.faults.drop_probability, 0.1);
    assert_eq!(config.seed, 0);
}
