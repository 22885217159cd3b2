//! Unauthorised peers on the rogue host (10.77.0.9) against the secured base over the
//! network: no TLS at all, TLS without a client certificate, a "torso" certificate signed by
//! a rogue CA, and valid certificates of the wrong identity (CN=monitor, CN=teleop) each
//! try to connect and publish `<ns>/cmd_vel/guide` at 0.3 m/s. The base must accept none of
//! it (its own receive counters, read by the watcher on the monitor host), the watcher must
//! hear none of it relayed, and the wheels never move; then a real CN=torso commander moves
//! the base (the same path works for the right identity).
//! Needs root and iproute2; skipped otherwise (a failure if `CI` is set).

#![allow(clippy::unwrap_used)]

mod netns;

use std::path::{Path, PathBuf};
use std::time::Duration;

use netns::*;

/// A PKI directory for `torso.json5` whose `torso.pem/.key` are `cert_dir/<id>.pem/.key`
/// and whose CA is `ca_dir/ca.pem`.
fn impostor_pki(net: &Net, name: &str, ca_dir: &Path, cert_dir: &Path, id: &str) -> PathBuf {
    let dir = net.dir().join(name);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy(ca_dir.join("ca.pem"), dir.join("ca.pem")).unwrap();
    std::fs::copy(cert_dir.join(format!("{id}.pem")), dir.join("torso.pem")).unwrap();
    std::fs::copy(cert_dir.join(format!("{id}.key")), dir.join("torso.key")).unwrap();
    dir
}

#[test]
fn unauthorised_peers_on_the_rogue_host_never_move_the_base() {
    let Some(net) = Net::up("sec") else { return };
    let (_base, watch) = net.base_and_watcher();
    let before = latest_diag(&watch).unwrap();
    let t0 = now_ns();
    let pki = net.pki();
    let rogue = pki.join("rogue");
    // A TLS client that trusts the real CA but presents no certificate.
    let no_cert = net.dir().join("no-cert.json5");
    std::fs::write(
        &no_cert,
        format!(
            r#"{{ mode: "peer", connect: {{ endpoints: ["tls/base.local:7447"] }},
                 scouting: {{ multicast: {{ enabled: false }} }},
                 transport: {{ link: {{ tls: {{ root_ca_certificate: "{}",
                   enable_mtls: false, verify_name_on_connect: true }} }} }} }}"#,
            pki.join("ca.pem").display()
        ),
    )
    .unwrap();
    let no_cert = no_cert.to_str().unwrap().to_owned();
    let attempts: Vec<(&str, Vec<&str>, PathBuf)> = vec![
        (
            "plain-tcp",
            vec!["--connect", "tcp/10.77.0.1:7447", "--no-multicast-scouting"],
            pki.clone(),
        ),
        ("tls-no-cert", vec!["--zenoh-config", &no_cert], pki.clone()),
        (
            "rogue-ca-torso",
            vec!["--zenoh-config", SECURE_TORSO],
            impostor_pki(&net, "rogue-ca", &pki, &rogue, "torso"),
        ),
        (
            "monitor-as-torso",
            vec!["--zenoh-config", SECURE_TORSO],
            impostor_pki(&net, "monitor-id", &pki, &pki, "monitor"),
        ),
        (
            "teleop-as-torso",
            vec!["--zenoh-config", SECURE_TORSO],
            impostor_pki(&net, "teleop-id", &pki, &pki, "teleop"),
        ),
    ];
    let mut procs = Vec::new();
    for (name, zargs, dir) in &attempts {
        let mut args = vec![
            "tool",
            "pub-cmd-vel",
            "--rate-hz",
            "50",
            "--x-mps",
            "0.3",
            "--duration-s",
            "2",
            "--node",
            "rogue",
            "--log-sends",
        ];
        args.extend(zargs.iter().copied());
        procs.push(net.spawn_with_pki("rogue", name, &args, dir));
    }
    std::thread::sleep(Duration::from_millis(3000));
    for p in &mut procs {
        // A peer whose link was refused may keep retrying; it has had its chance.
        p.wait_exit(Duration::from_secs(2));
    }
    std::thread::sleep(Duration::from_millis(300));
    let t1 = now_ns();
    let d = latest_diag(&watch).unwrap();
    let delta = |c: &str| counter(&d, c) - counter(&before, c);
    // Every receive counter the base has (named ones always, so a missing key cannot hide
    // a count).
    let mut names: Vec<String> = [
        "rx.accepted",
        "rx.malformed",
        "rx.oversize",
        "rx.unknown_schema",
        "rx.stale",
        "rx.future",
        "rx.duplicate",
        "cmd_vel.unknown_source",
        "cmd_vel.source_mismatch",
    ]
    .map(String::from)
    .to_vec();
    names.extend(
        d.keys()
            .filter(|k| k.starts_with("rx.") || k.starts_with("cmd_vel."))
            .cloned(),
    );
    names.sort();
    names.dedup();
    let rx: Vec<(String, u64)> = names.iter().map(|k| (k.clone(), delta(k))).collect();
    let relayed = cmds(&watch).iter().filter(|c| c.t_ns >= t0).count();
    for (name, _, _) in &attempts {
        let p = procs.iter().find(|p| p.name == *name).unwrap();
        let sent = p.lines().iter().filter(|v| v["kind"] == "sent").count();
        println!("{name}: {sent} commands published on the rogue's side");
    }
    println!(
        "base receive counters over the attack: {rx:?}; commands relayed to the monitor: \
         {relayed}"
    );
    assert!(rx.iter().all(|(_, v)| *v == 0), "{rx:?}");
    assert_eq!(relayed, 0);
    assert_stopped_between(&watch, t0, t1, "rogue peers");

    // Control: the real torso identity, same base, same path.
    let _cmdr = net.commander("torso", 0.3, &[]);
    wait_until("the base moving", Duration::from_secs(15), || {
        moving(&watch)
    });
    let d = latest_diag(&watch).unwrap();
    println!(
        "CN=torso commander: base accepted {} commands, wheel speed command {:.3} m/s",
        counter(&d, "rx.accepted") - counter(&before, "rx.accepted"),
        states(&watch).last().unwrap().speed
    );
    assert!(counter(&d, "rx.accepted") > counter(&before, "rx.accepted"));
}
