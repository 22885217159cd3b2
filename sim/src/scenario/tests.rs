use super::*;

const MINIMAL: &str = r#"
name = "t"
world = "open"
start_pose = "origin"
duration_s = 1.0
[operator]
kind = "scripted"
segments = []
"#;

fn err_of(text: &str) -> String {
    Scenario::from_toml_str(text, None).unwrap_err().to_string()
}

fn field_of(text: &str) -> String {
    match Scenario::from_toml_str(text, None).unwrap_err() {
        ScenarioError::Invalid { field, .. } => field,
        e => panic!("expected an invalid field, got {e}"),
    }
}

#[test]
fn every_builtin_scenario_loads() {
    for name in Scenario::builtin_names() {
        let s = Scenario::builtin(name).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(s.name(), name);
    }
    assert!(Scenario::builtin("doorway.toml").is_ok());
    let e = Scenario::builtin("nope").unwrap_err().to_string();
    assert!(e.contains("doorway") && e.contains("nope"), "{e}");
}

#[test]
fn defaults_are_the_documented_ones() {
    let s = Scenario::from_toml_str(MINIMAL, None).unwrap();
    assert_eq!(s.seed, 0);
    assert_eq!(s.file.robot, "irl1");
    assert_eq!(s.file.rates, Rates::default());
    assert_eq!(s.file.rates.physics_hz, 1000);
    assert_eq!(s.file.rates.operator_hz, 100);
    assert_eq!(s.file.estimator_mode, EstimatorModeSpec::Exact);
    assert_eq!(s.file.gain_set, None);
    assert!(s.file.guidance.min_turning_radius && s.file.guidance.spin);
    // Defaults set no node parameter: a scenario of defaults runs against any node.
    assert!(s.node_params().is_empty());
    assert!(s.file.end.is_time_only());
    assert_eq!(s.arm_home_rad, DEFAULT_ARM_HOME_RAD.to_vec());
    assert_eq!(s.start, Pose2::ORIGIN);
}

#[test]
fn unknown_keys_are_refused_everywhere() {
    for (extra, key) in [
        ("colour = 1\n", "colour"),
        ("[rates]\nphysic_hz = 10\n", "physic_hz"),
        ("[guidance]\nspinn = true\n", "spinn"),
        ("[end]\nregion = \"goal\"\n", "region"),
    ] {
        let e = err_of(&format!("{MINIMAL}{extra}"));
        assert!(e.contains(key), "{key}: {e}");
    }
    let e = err_of(&MINIMAL.replace("segments = []", "segments = []\nhold = \"left\""));
    assert!(e.contains("hold"), "{e}");
    let e = err_of(&format!(
        "{MINIMAL}[[faults]]\nkind = \"command_loss\"\nstart_s = 1.0\nend_s = 2.0\nextra = 1\n"
    ));
    assert!(e.contains("extra"), "{e}");
    let e = err_of(&format!("{MINIMAL}[[faults]]\nkind = \"gremlins\"\n"));
    assert!(e.contains("gremlins"), "{e}");
}

/// The minimal scripted scenario with one hand move of the left gripper (and a grip).
fn hand_move(grip: bool, start_s: &str, end_s: &str, delta_b_m: &str) -> String {
    let grip = if grip {
        "grip = { stiffness_n_per_m = 300.0, damping_ns_per_m = 30.0 }\n"
    } else {
        ""
    };
    MINIMAL.replace(
        "segments = []",
        &format!(
            "segments = []\n{grip}[[operator.moves]]\narm = \"left\"\nstart_s = {start_s}\nend_s = {end_s}\ndelta_b_m = {delta_b_m}"
        ),
    )
}

#[test]
fn invalid_values_name_their_field() {
    let cases = [
        (MINIMAL.replace("duration_s = 1.0", "duration_s = 0.0"), "duration_s"),
        (MINIMAL.replace("name = \"t\"", "name = \" \""), "name"),
        (MINIMAL.replace("\"origin\"", "\"nowhere\""), "start_pose"),
        (format!("{MINIMAL}[rates]\noperator_hz = 300\n"), "rates.operator_hz"),
        (format!("{MINIMAL}[rates]\nphysics_hz = 3\n"), "rates.physics_hz"),
        (format!("{MINIMAL}[rates]\noperator_hz = 0\n"), "rates.operator_hz"),
        (format!("{MINIMAL}[end]\nin_region = \"goal\"\n"), "end.in_region"),
        (
            format!("{MINIMAL}[guidance]\nk_f_m_per_ns = -1.0\n"),
            "guidance.k_f_m_per_ns",
        ),
        (format!("arm_home_rad = [0.0, 0.0]\n{MINIMAL}"), "arm_home_rad"),
        (
            format!("arm_home_rad = [0.0, 0.0, 0.0, 3.0]\n{MINIMAL}"),
            "arm_home_rad[3]",
        ),
        (
            format!("{MINIMAL}[[faults]]\nkind = \"command_loss\"\nstart_s = 2.0\nend_s = 1.0\n"),
            "faults[0].end_s",
        ),
        (
            format!("{MINIMAL}[[faults]]\nkind = \"can_drop\"\nfraction = 1.5\n"),
            "faults[0].fraction",
        ),
        (
            format!("{MINIMAL}[[faults]]\nkind = \"joint_noise\"\nstd_rad = -0.1\n"),
            "faults[0].std_rad",
        ),
        (
            format!("{MINIMAL}[[faults]]\nkind = \"device_silent\"\ncan_node = 60\nat_s = 1.0\n"),
            "faults[0].can_node",
        ),
        (
            format!("{MINIMAL}[[faults]]\nkind = \"device_bus_off\"\ncan_node = 60\nat_s = 1.0\n"),
            "faults[0].can_node",
        ),
        (
            format!("{MINIMAL}[[faults]]\nkind = \"device_bus_off\"\ncan_node = 9\nat_s = -1.0\n"),
            "faults[0].at_s",
        ),
        (
            MINIMAL.replace(
                "segments = []",
                "[[operator.segments]]\narm = \"left\"\nstart_s = 1.0\nend_s = 0.5\nforce_n = [1.0, 0.0, 0.0]\nframe = \"base\"",
            ),
            "operator.segments[0].end_s",
        ),
        (
            MINIMAL.replace(
                "segments = []",
                "segments = []\ngrip = { stiffness_n_per_m = -300.0, damping_ns_per_m = 30.0 }",
            ),
            "operator.grip.stiffness_n_per_m",
        ),
        (
            MINIMAL.replace(
                "segments = []",
                "segments = []\ngrip = { stiffness_n_per_m = 300.0, damping_ns_per_m = nan }",
            ),
            "operator.grip.damping_ns_per_m",
        ),
        (
            MINIMAL.replace(
                "segments = []",
                "segments = []
grip = { stiffness_n_per_m = 300.0, damping_ns_per_m = 30.0, planar_stiffness_n_per_m = -1.0 }",
            ),
            "operator.grip.planar_stiffness_n_per_m",
        ),
        (hand_move(false, "0.5", "1.0", "[0.0, 0.0, 0.3]"), "operator.moves"),
        (
            hand_move(true, "0.5", "1.0", "[0.0, 0.0, inf]"),
            "operator.moves[0].delta_b_m[2]",
        ),
        (
            hand_move(true, "1.0", "1.0", "[0.0, 0.0, 0.3]"),
            "operator.moves[0].end_s",
        ),
    ];
    for (text, field) in cases {
        assert_eq!(field_of(&text), field, "{text}");
    }
}

#[test]
fn operator_paths_and_params_are_checked() {
    let guide = |extra: &str| {
        format!(
            "name = \"g\"\nworld = \"doorway\"\nduration_s = 10.0\n[operator]\nkind = \"guide\"\nhold = \"both\"\n{extra}"
        )
    };
    assert!(Scenario::from_toml_str(&guide(""), None).is_ok());
    assert_eq!(field_of(&guide("path = \"nope\"\n")), "operator.path");
    assert_eq!(
        field_of(&guide("[operator.params]\nno_such_param = 1.0\n")),
        "operator.params.no_such_param"
    );
    let e = err_of(&guide("").replace("\"both\"", "\"tail\""));
    assert!(e.contains("tail"), "{e}");
}

#[test]
fn missing_files_are_named() {
    let e = err_of(&MINIMAL.replace("\"open\"", "\"/no/such/world.toml\""));
    assert!(
        e.contains("world") && e.contains("/no/such/world.toml"),
        "{e}"
    );
    let e = err_of(&format!("robot = \"/no/robot.toml\"\n{MINIMAL}"));
    assert!(e.contains("robot") && e.contains("/no/robot.toml"), "{e}");
    let e = Scenario::load("/no/such/scenario.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("/no/such/scenario.toml"), "{e}");
}

#[test]
fn relative_world_paths_use_the_scenario_directory() {
    let dir = std::env::temp_dir().join(format!("handguide-scenario-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("w.toml"), crate::world::DOORWAY_TOML).unwrap();
    std::fs::write(
        dir.join("s.toml"),
        MINIMAL
            .replace("\"open\"", "\"w.toml\"")
            .replace("\"origin\"", "\"start\""),
    )
    .unwrap();
    let s = Scenario::load(dir.join("s.toml")).unwrap();
    assert_eq!(s.world.name, "doorway");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn controller_options_become_node_parameters_and_removed_keys_are_errors() {
    let s = Scenario::from_toml_str(
        &format!(
            "estimator_mode = \"paper\"\ngain_set = \"paper\"\n{MINIMAL}[guidance]\nicr_zone = false\nspin = false\nk_f_m_per_ns = 0.05\ndeadband_force_n = 2.0\nmapping = \"admittance\"\nadmittance_mass_kg = 12.0\n[steering]\ncompensate_steer_rate = true\n"
        ),
        None,
    )
    .unwrap();
    let p: Vec<(&str, &str)> = s.node_params().iter().map(|p| (p.node, p.name)).collect();
    assert_eq!(
        p,
        [
            ("guide", "estimator.mode"),
            ("guide", "guidance.gain_set"),
            ("guide", "guidance.icr_zone_ratio"),
            ("base", "limits.icr_zone_ratio"),
            ("guide", "guidance.spin"),
            ("guide", "guidance.k_f_m_per_ns"),
            ("guide", "guidance.deadband_force_n"),
            ("guide", "guidance.admittance.mass_kg"),
            ("guide", "guidance.mapping"),
            ("base", "steering.compensate_steer_rate"),
        ]
    );
    assert_eq!(s.node_params()[0].value, ParamValue::Text("paper".into()));
    assert_eq!(s.node_params()[1].value, ParamValue::Text("paper".into()));
    // The description's own gains set nothing; a set the robot does not have is an error
    // naming the field and the sets it has.
    let d = Scenario::from_toml_str(&format!("gain_set = \"default\"\n{MINIMAL}"), None).unwrap();
    assert!(d.node_params().is_empty());
    let e = Scenario::from_toml_str(&format!("gain_set = \"fast\"\n{MINIMAL}"), None).unwrap_err();
    let e = e.to_string();
    assert!(
        e.contains("gain_set") && e.contains("default, paper"),
        "{e}"
    );
    let e = Scenario::from_toml_str(
        &format!("{MINIMAL}[guidance]\ndeadband_force_n = -1.0\n"),
        None,
    )
    .unwrap_err();
    assert!(e.to_string().contains("guidance.deadband_force_n"), "{e}");
    // The built-in runner's own options are gone: the base's watchdog and its handling of
    // reorientations are the base node's, the controllers' rates the nodes' configs.
    for removed in [
        "[steering]\ncommand_timeout_s = 0.25\n",
        "[steering]\nhold_command_while_reorienting = true\n",
        "[rates]\nguidance_hz = 100\n",
        "[rates]\narm_control_hz = 1000\n",
    ] {
        let e = Scenario::from_toml_str(&format!("{MINIMAL}{removed}"), None).unwrap_err();
        assert!(e.to_string().contains("unknown field"), "{removed}: {e}");
    }
}

#[test]
fn with_seed_changes_the_seed() {
    let s = Scenario::builtin("doorway").unwrap().with_seed(42).unwrap();
    assert_eq!(s.seed, 42);
    assert_eq!(s.file.seed, 1);
}

#[test]
fn device_bus_off_cuts_the_device_off_the_bus() {
    let text = format!(
        "{MINIMAL}[[faults]]\nkind = \"device_bus_off\"\ncan_node = 10\nat_s = 0.5\nuntil_s = 0.8\n"
    );
    let s = Scenario::from_toml_str(&text, None).unwrap();
    // On the simulated bus: frames from node 10 stop at 0.5 s, come back after 0.8 s.
    let mut hw = crate::hardware::SimHardware::new(&s, &["base"]).unwrap();
    let mut from_10 = [0u32; 3];
    let mut changes = Vec::new();
    while hw.step() {
        changes.extend(hw.take_fault_changes());
        for f in hw.take_received(0) {
            let (_, node) = handguide_protocol::can::id::split_id(f.frame.id());
            if node == 10 {
                let t = f.end_ns as f64 * 1e-9;
                let i = if t < 0.5 {
                    0
                } else if t < 0.8 {
                    1
                } else {
                    2
                };
                from_10[i] += 1;
            }
        }
    }
    println!("frames from wheel module 10 before / during / after bus-off: {from_10:?}");
    assert!(from_10[0] >= 4, "{from_10:?}");
    assert!(from_10[1] <= 1, "{from_10:?}"); // a frame on the wire completes
    assert!(from_10[2] >= 1, "{from_10:?}");
    // The window is reported once as it begins and once as it ends, at the step that
    // applied it (1 ms steps: the first step at or after 0.5 s and 0.8 s).
    let at: Vec<_> = changes
        .iter()
        .map(|c| (c.kind, c.can_node, c.on, c.sim_ns))
        .collect();
    assert_eq!(
        at,
        [
            ("device_bus_off", 10, true, 500_000_000),
            ("device_bus_off", 10, false, 800_000_000)
        ],
        "{changes:?}"
    );
}

#[test]
fn a_silent_window_is_reported_as_it_begins_and_ends_and_the_module_goes_quiet() {
    let text = format!(
        "{MINIMAL}[[faults]]\nkind = \"device_silent\"\ncan_node = 11\nat_s = 0.3\nuntil_s = 0.6\n"
    );
    let s = Scenario::from_toml_str(&text, None).unwrap();
    let mut hw = crate::hardware::SimHardware::new(&s, &["base"]).unwrap();
    let (mut changes, mut heard_while_silent, mut heard_after) = (Vec::new(), 0, 0);
    while hw.step() {
        changes.extend(
            hw.take_fault_changes()
                .map(|c| (c.kind, c.can_node, c.on, c.sim_ns)),
        );
        for f in hw.take_received(0) {
            let (_, node) = handguide_protocol::can::id::split_id(f.frame.id());
            let t = f.end_ns as f64 * 1e-9;
            if node == 11 && (0.302..0.6).contains(&t) {
                heard_while_silent += 1;
            }
            if node == 11 && t >= 0.6 {
                heard_after += 1;
            }
        }
    }
    assert_eq!(
        changes,
        [
            ("device_silent", 11, true, 300_000_000),
            ("device_silent", 11, false, 600_000_000)
        ]
    );
    assert_eq!(heard_while_silent, 0);
    assert!(heard_after >= 1, "module 11 never spoke again");
}
