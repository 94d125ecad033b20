//! Words for pictures: axis labels with units and human titles of metric columns.
//! It knows the names of config keys and result columns, never their values.

/// The unit of a config key, by its last segment (`trajectory.vm`, `arm.links.*.E`, `vm`).
/// Empty for dimensionless keys (a ratio, a count).
pub fn key_unit(path_or_name: &str) -> &'static str {
    let last = path_or_name
        .rsplit('.')
        .find(|s| s.parse::<usize>().is_err() && *s != "*")
        .unwrap_or(path_or_name);
    // `vm_1`, `t_acc_2`: per-joint derived columns carry the unit of their key
    let base = match last.rsplit_once('_') {
        Some((b, j)) if j.parse::<usize>().is_ok() => b,
        _ => last,
    };
    match base {
        "vm" => "rad/s",
        "t_acc" | "t_f" | "t_end" | "dt" | "sample_dt" => "s",
        "E" | "yield_strength" => "Pa",
        "I" => "m^4",
        "rho" => "kg/m^3",
        "area" => "m^2",
        "length" | "outer_fibre" | "settle_band" => "m",
        "g" => "m/s^2",
        "kf" | "kp" => "N m/rad",
        "kd" | "friction" => "N m s/rad",
        "hub_inertia" | "motor_inertia" | "payload_inertia" => "kg m^2",
        "motor_mass" => "kg",
        "q_start" | "q_end" => "rad",
        _ => "",
    }
}

/// The unit of a metric column (for colour bars and the README's table).
pub fn metric_unit(column: &str) -> &'static str {
    let base = column.trim_end_matches(|c: char| c.is_ascii_digit() || c == '_');
    match base {
        "err_max" => "rad",
        "err_pct" | "paper_err" => "%",
        "tip_err_max" | "tip_err_tf" | "defl_max" | "residual_amp" | "residual_rigid_amp" => "m",
        "settle_time" | "dt" => "s",
        "tau_peak" | "tau_rms" => "N m",
        "work_net" | "work_pos" => "J",
        "stress_max" => "Pa",
        _ => "",
    }
}

/// An axis label: the name, its unit in brackets, and ", log" on a log-spaced axis:
/// `vm [rad/s]`, `E [Pa], log`, `payload_ratio`.
pub fn axis_label(name: &str, path: &str, log: bool) -> String {
    let unit = match key_unit(path) {
        "" => key_unit(name),
        u => u,
    };
    let mut s = name.to_string();
    if !unit.is_empty() {
        s.push_str(&format!(" [{unit}]"));
    }
    if log {
        s.push_str(", log");
    }
    s
}

/// `err_pct_2` -> (`err_pct`, Some(2)); `tip_err_max` -> (`tip_err_max`, None).
fn split_index(column: &str) -> (&str, Option<usize>) {
    match column.rsplit_once('_') {
        Some((base, j)) if j.parse::<usize>().is_ok() => (base, j.parse().ok()),
        _ => (column, None),
    }
}

/// What a metric column means, in words a reader of a picture needs, with its unit:
/// `err_pct_2` of FF -> "FF joint 2 error, % of travel".
pub fn metric_title(column: &str, model: &str) -> String {
    let (base, j) = split_index(column);
    let j = j.map(|j| j.to_string()).unwrap_or_default();
    let what = match base {
        "err_max" => format!("joint {j} error, max over the move [rad]"),
        "err_pct" => format!("joint {j} error, % of travel"),
        "paper_err" => format!("joint {j} error at t_f, % of the paper's reference"),
        "tip_err_max" => "tip error, max over the move [m]".into(),
        "tip_err_tf" => "tip error at t_f [m]".into(),
        "defl_max" => format!("link {j} tip deflection, max [m]"),
        "residual_amp" => "residual tip vibration after t_f [m]".into(),
        "settle_time" => "settling time after t_f [s]".into(),
        "tau_peak" => format!("joint {j} torque, peak [N m]"),
        "tau_rms" => format!("joint {j} torque, RMS [N m]"),
        "energy" => "actuator energy [J]".into(),
        "stress_max" => format!("link {j} bending stress, max [Pa]"),
        "steps" => "integrator steps".into(),
        "dt" => "time step [s]".into(),
        _ => column.to_string(),
    };
    if model.is_empty() {
        what
    } else {
        format!("{model} {what}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn units_follow_the_key_not_its_index() {
        assert_eq!(axis_label("vm", "trajectory.vm", false), "vm [rad/s]");
        assert_eq!(axis_label("E", "arm.links.*.E", true), "E [Pa], log");
        assert_eq!(axis_label("E2", "arm.links.1.E", false), "E2 [Pa]");
        assert_eq!(axis_label("t_acc_1", "t_acc_1", false), "t_acc_1 [s]");
        assert_eq!(
            axis_label("payload_ratio", "arm.payload_ratio", false),
            "payload_ratio"
        );
        assert_eq!(
            metric_title("err_pct_2", "FF"),
            "FF joint 2 error, % of travel"
        );
    }
}
