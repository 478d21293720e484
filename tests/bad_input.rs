//! Malformed problems: each gives a `ConfigError` that names the field, and nothing panics.

mod common;

use diffsim::Problem;

const BASE: &str = include_str!("data/seed_noisy.yaml");

/// `BASE` with `from` replaced by `to` (which must occur).
fn edit(from: &str, to: &str) -> String {
    assert!(
        BASE.contains(from),
        "test bug: {from:?} not in the base problem"
    );
    BASE.replacen(from, to, 1)
}

fn expect_error(label: &str, yaml: &str, field: &str, words: &str) {
    let result = std::panic::catch_unwind(|| Problem::from_yaml_str(yaml));
    let result = result.unwrap_or_else(|_| panic!("{label}: panicked"));
    let err = match result {
        Ok(_) => panic!("{label}: accepted"),
        Err(e) => e,
    };
    assert_eq!(err.field, field, "{label}: {err}");
    let text = err.to_string();
    assert!(text.starts_with(field), "{label}: {text}");
    assert!(text.contains(words), "{label}: {text:?} lacks {words:?}");
}

#[test]
fn malformed_problems_name_the_field() {
    let cases: Vec<(&str, String, &str, &str)> = vec![
        (
            "missing sim_time",
            edit("sim_time: 5.0\n", ""),
            "sim_time",
            "missing",
        ),
        (
            "missing robot field",
            edit("  time_constant: 0.05\n", ""),
            "robot.time_constant",
            "missing",
        ),
        (
            "missing estimator type",
            edit("  type: \"kf\"\n", ""),
            "estimator.type",
            "missing",
        ),
        (
            "missing section",
            edit(
                "controller:\n  gains: [5.0, 5.0, 3.0, 0.4, 0.4, 0.2, 0.2]\n",
                "",
            ),
            "controller",
            "missing",
        ),
        (
            "wrong type string",
            edit("wheel_radius: 0.016", "wheel_radius: abc"),
            "robot.wheel_radius",
            "invalid type",
        ),
        (
            "wrong type list for number",
            edit("sim_time: 5.0", "sim_time: [5.0]"),
            "sim_time",
            "invalid type",
        ),
        (
            "goal with 1 number",
            edit("goal:  [2.0, 1.0, 1.57]", "goal: [2.0]"),
            "goal",
            "got 1",
        ),
        (
            "goal with 4 numbers",
            edit("goal:  [2.0, 1.0, 1.57]", "goal: [2.0, 1.0, 1.57, 0]"),
            "goal",
            "got 4",
        ),
        (
            "start with 1 number",
            edit("start: [0.0, 0.0, 0.0]", "start: [0.0]"),
            "start",
            "got 1",
        ),
        (
            "waypoint with 4 numbers",
            edit("[0.5, 0.0, -1.57]", "[0.5, 0.0, -1.57, 2]"),
            "planner.waypoints[0]",
            "got 4",
        ),
        (
            "waypoint with 1 number",
            edit("[1.0, 0.5,  1.57]", "[1.0]"),
            "planner.waypoints[1]",
            "got 1",
        ),
        (
            "bounds with 3 numbers",
            edit("min: [-5, -5]", "min: [-5, -5, 0]"),
            "environment.min",
            "expected 2 numbers",
        ),
        (
            "gains with 6 numbers",
            edit(
                "[5.0, 5.0, 3.0, 0.4, 0.4, 0.2, 0.2]",
                "[5.0, 5.0, 3.0, 0.4, 0.4, 0.2]",
            ),
            "controller.gains",
            "expected 7 gains",
        ),
        (
            "negative time_step",
            edit("time_step: 0.01", "time_step: -0.01"),
            "time_step",
            "must be > 0",
        ),
        (
            "zero time_step",
            edit("time_step: 0.01", "time_step: 0"),
            "time_step",
            "must be > 0",
        ),
        (
            "time_step > sim_time",
            edit("time_step: 0.01", "time_step: 6.0"),
            "time_step",
            "<= sim_time",
        ),
        (
            "NaN time_step",
            edit("time_step: 0.01", "time_step: .nan"),
            "time_step",
            "finite",
        ),
        (
            "inf sim_time",
            edit("sim_time: 5.0", "sim_time: .inf"),
            "sim_time",
            "finite",
        ),
        (
            "NaN waypoint",
            edit("[0.5, 0.0, -1.57]", "[.nan, 0.0, -1.57]"),
            "planner.waypoints[0][0]",
            "finite",
        ),
        (
            "inf heading",
            edit("goal:  [2.0, 1.0, 1.57]", "goal: [2.0, 1.0, .inf]"),
            "goal[2]",
            "finite",
        ),
        (
            "negative noise",
            edit("noise_angle: 0.07", "noise_angle: -0.07"),
            "estimator.noise_angle",
            ">= 0",
        ),
        (
            "negative process noise",
            edit("proc_pos_std: 0.7", "proc_pos_std: -1"),
            "estimator.proc_pos_std",
            ">= 0",
        ),
        (
            "negative time constant",
            edit("time_constant: 0.05", "time_constant: -0.1"),
            "robot.time_constant",
            "must be >= 0, got -0.1",
        ),
        (
            "delay past its limit",
            edit(
                "time_constant: 0.05",
                "time_constant: 0.05\n  delay_ticks: 11",
            ),
            "robot.delay_ticks",
            "must be in [0, 10] ticks, got 11",
        ),
        (
            "negative delay",
            edit(
                "time_constant: 0.05",
                "time_constant: 0.05\n  delay_ticks: -1",
            ),
            "robot.delay_ticks",
            "-1",
        ),
        (
            "fractional delay",
            edit(
                "time_constant: 0.05",
                "time_constant: 0.05\n  delay_ticks: 2.5",
            ),
            "robot.delay_ticks",
            "2.5",
        ),
        (
            "motor damping below its range",
            edit(
                "time_constant: 0.05",
                "time_constant: 0.05\n  motor_damping: 0.01",
            ),
            "robot.motor_damping",
            "0.01",
        ),
        (
            "motor damping above its range",
            edit(
                "time_constant: 0.05",
                "time_constant: 0.05\n  motor_damping: 6",
            ),
            "robot.motor_damping",
            "6",
        ),
        (
            "motor damping NaN",
            edit(
                "time_constant: 0.05",
                "time_constant: 0.05\n  motor_damping: .nan",
            ),
            "robot.motor_damping",
            "finite",
        ),
        (
            "motor damping not a number",
            edit(
                "time_constant: 0.05",
                "time_constant: 0.05\n  motor_damping: high",
            ),
            "robot.motor_damping",
            "high",
        ),
        (
            "slip = 1",
            edit("slip_r: 0.4", "slip_r: 1.0"),
            "robot.slip_r",
            "[0, 1)",
        ),
        (
            "negative slip",
            edit("slip_l: 0.5", "slip_l: -0.1"),
            "robot.slip_l",
            ">= 0",
        ),
        (
            "zero wheel radius",
            edit("wheel_radius: 0.016", "wheel_radius: 0"),
            "robot.wheel_radius",
            "> 0",
        ),
        (
            "zero estimator wheel radius",
            edit("wheel_radius: 0.015", "wheel_radius: 0.0"),
            "estimator.wheel_radius",
            "> 0",
        ),
        (
            "zero max wheel speed",
            edit("max_wheel_speed: 40.0", "max_wheel_speed: 0"),
            "robot.max_wheel_speed",
            "> 0",
        ),
        (
            "negative gain",
            edit(
                "[5.0, 5.0, 3.0, 0.4, 0.4, 0.2, 0.2]",
                "[5.0, 5.0, -3.0, 0.4, 0.4, 0.2, 0.2]",
            ),
            "controller.gains.ktheta",
            ">= 0",
        ),
        (
            "waypoints not a list",
            edit(
                "  waypoints:\n    - [0.5, 0.0, -1.57]\n    - [1.0, 0.5,  1.57]\n",
                "  waypoints: 3\n",
            ),
            "planner.waypoints",
            "expected a sequence",
        ),
        (
            "waypoints a mapping",
            edit(
                "  waypoints:\n    - [0.5, 0.0, -1.57]\n    - [1.0, 0.5,  1.57]\n",
                "  waypoints: {a: 1}\n",
            ),
            "planner.waypoints",
            "invalid type",
        ),
        (
            "unknown top-level key",
            edit("sim_time: 5.0", "sim_time: 5.0\nsimtime: 5.0"),
            "simtime",
            "unknown key",
        ),
        (
            "typo in robot key",
            edit("slip_l: 0.5", "slipl: 0.5"),
            "robot.slipl",
            "unknown key",
        ),
        (
            "unknown estimator kind",
            edit("type: \"kf\"", "type: ukf"),
            "estimator.type",
            "unknown variant",
        ),
        (
            "unknown robot type",
            edit("robot:\n", "robot:\n  type: tricycle\n"),
            "robot.type",
            "unknown variant",
        ),
        (
            "planner time zero",
            edit("  time: 4.0", "  time: 0"),
            "planner.time",
            "> 0",
        ),
        (
            "bounds inverted",
            edit("max: [5, 5]", "max: [-6, 5]"),
            "environment.max",
            "must be >",
        ),
        (
            "obstacle without size or radius",
            edit("obstacles: []", "obstacles: [{center: [1, 1]}]"),
            "environment.obstacles[0]",
            "exactly one",
        ),
        (
            "obstacle with both",
            edit(
                "obstacles: []",
                "obstacles: [{center: [1, 1], size: [1, 1], radius: 1}]",
            ),
            "environment.obstacles[0]",
            "exactly one",
        ),
        (
            "obstacle negative size",
            edit(
                "obstacles: []",
                "obstacles: [{center: [1, 1], size: [1, -1]}]",
            ),
            "environment.obstacles[0].size",
            "> 0",
        ),
        (
            "obstacle typo",
            edit("obstacles: []", "obstacles: [{center: [1, 1], radus: 1}]"),
            "environment.obstacles[0].radus",
            "unknown key",
        ),
        (
            "obstacle centre of 4",
            edit(
                "obstacles: []",
                "obstacles: [{center: [1, 1, 1, 1], radius: 1}]",
            ),
            "environment.obstacles[0].center",
            "got 4",
        ),
        (
            "too many ticks",
            edit("time_step: 0.01", "time_step: 0.00000000001"),
            "time_step",
            "at most",
        ),
        ("empty file", String::new(), "(document)", "empty"),
        (
            "only a comment",
            "# nothing here\n".into(),
            "(document)",
            "empty",
        ),
        (
            "not YAML: a scalar",
            "hello world".into(),
            "(document)",
            "invalid type",
        ),
        (
            "not YAML: a list",
            "- 1\n- 2\n".into(),
            "(document)",
            "invalid type",
        ),
        (
            "not YAML: unterminated string",
            "sim_time: 5.0\ntime_step: \"0.01\n".into(),
            "time_step",
            "unexpected end of stream, while scanning a quoted scalar",
        ),
        (
            "not YAML: tab indentation",
            "\t\tsim_time: 5".into(),
            "(document)",
            "not a valid YAML problem",
        ),
        (
            "not YAML: unclosed list",
            "[1, 2".into(),
            "(document)",
            "invalid type",
        ),
        (
            "not YAML: tabs and braces",
            "{{{ \t ]]]".into(),
            "(document)",
            "",
        ),
    ];
    assert!(cases.len() >= 30);
    for (label, yaml, field, words) in &cases {
        expect_error(label, yaml, field, words);
    }
}

#[test]
fn parse_errors_carry_the_line() {
    let err =
        Problem::from_yaml_str(&edit("wheel_radius: 0.016", "wheel_radius: abc")).unwrap_err();
    let line = BASE
        .lines()
        .position(|l| l.contains("wheel_radius: 0.016"))
        .unwrap()
        + 1;
    assert_eq!(err.line, Some(line), "{err}");
    assert!(err.to_string().ends_with(&format!("(line {line})")));
}

#[test]
fn missing_file_and_binary_file() {
    let err = Problem::from_path("/nonexistent/problem.yaml").unwrap_err();
    assert!(err.message.contains("cannot read"), "{err}");
    let bin = std::env::temp_dir().join("diffsim_binary_problem.yaml");
    std::fs::write(&bin, [0u8, 159, 146, 150, 255, 0, 1]).unwrap();
    let err = Problem::from_path(&bin).unwrap_err();
    assert_eq!(err.field, "(document)", "{err}");
}

#[test]
fn degenerate_but_valid_problems_plan_finite_references() {
    let cases = [
        edit(
            "    - [0.5, 0.0, -1.57]\n",
            "    - [0.5, 0.0, -1.57]\n    - [0.5, 0.0, -1.57]\n",
        ),
        edit(
            "    - [0.5, 0.0, -1.57]\n    - [1.0, 0.5,  1.57]\n",
            "    - [0.0, 0.0, 1.57]\n",
        ),
        edit("goal:  [2.0, 1.0, 1.57]", "goal: [0.0, 0.0]"),
        edit(
            "  waypoints:\n    - [0.5, 0.0, -1.57]\n    - [1.0, 0.5,  1.57]\n",
            "  waypoints: []\n",
        ),
    ];
    for yaml in &cases {
        let p = Problem::from_yaml_str(yaml).unwrap_or_else(|e| panic!("{e}\n{yaml}"));
        assert!(p
            .reference()
            .samples()
            .iter()
            .all(|s| [s.x, s.y, s.theta, s.v, s.omega]
                .iter()
                .all(|v| v.is_finite())));
        let m = diffsim::Sim::new(std::sync::Arc::new(p), 1).run();
        assert!(m.tracking_cost.is_finite());
    }
}

#[test]
fn unsolvable_planner_input_is_an_error_not_nan() {
    // Out of the physical range: refused before the planner sees it.
    let err = Problem::from_yaml_str(&edit("goal:  [2.0, 1.0, 1.57]", "goal: [1.0e308, 1.0e308]"))
        .unwrap_err();
    assert_eq!(err.field, "goal[0]", "{err}");
    assert!(
        err.message.contains("must be in [-10000, 10000] m"),
        "{err}"
    );
}
