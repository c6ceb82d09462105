//! `run.csv`: one row per control period.

use std::io::Write;

/// One row of `run.csv`: the plant's true state, what the sensors read, what was applied, and
/// (closed loop only) the controller's reference model and adaptive signals.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Row {
    /// Time (s).
    pub t_s: f64,
    /// Cart position (m).
    pub x_m: f64,
    /// Root angle (rad).
    pub theta_rad: f64,
    /// Cart velocity (m/s).
    pub xdot_m_s: f64,
    /// Root angular rate (rad/s).
    pub thetadot_rad_s: f64,
    /// Tip deflection w(L) (m).
    pub tip_w_m: f64,
    /// Sensed y1 (m).
    pub y1_m: f64,
    /// Sensed y2 (rad).
    pub y2_rad: f64,
    /// Sensed y3 (m/s^2).
    pub y3_m_s2: f64,
    /// Applied u1 (V).
    pub u1_v: f64,
    /// Applied u2 (N).
    pub u2_n: f64,
    /// Total mechanical energy (J).
    pub energy_j: f64,
    /// Controller-side columns, closed loop only.
    pub ctrl: Option<ControllerColumns>,
    /// The cart set-point in the sample (m), a last column `cart_setpoint_m` when the run has a
    /// `--setpoint` (None: the column is absent, the file as before set-points existed).
    pub setpoint_m: Option<f64>,
}

/// The controller's reference model and adaptive signals for one row.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ControllerColumns {
    /// Reference model x (m).
    pub x_ref_m: f64,
    /// Reference model theta (rad).
    pub theta_ref_rad: f64,
    /// Reference model tip acceleration (m/s^2).
    pub y3_ref_m_s2: f64,
    /// u_ad1 (V).
    pub u_ad1: f64,
    /// u_ad2 (N).
    pub u_ad2: f64,
    /// ||M-hat||_F.
    pub norm_m: f64,
    /// ||N-hat||_F.
    pub norm_n: f64,
}

impl Row {
    /// The row of one period: the plant's state `o` and the `sample` taken at t_k, the inputs
    /// (u1 in V, u2 in N) held over the period, and the controller's columns if any.
    pub fn of_period(
        o: &crate::plant::Observation,
        sample: &fip_shared::SensorSample,
        (u1_v, u2_n): (f64, f64),
        ctrl: Option<ControllerColumns>,
    ) -> Self {
        Self {
            t_s: o.t_s,
            x_m: o.x_m,
            theta_rad: o.theta_rad,
            xdot_m_s: o.xdot_m_s,
            thetadot_rad_s: o.thetadot_rad_s,
            tip_w_m: o.tip_w_m,
            y1_m: sample.y1_m as f64,
            y2_rad: sample.y2_rad as f64,
            y3_m_s2: sample.y3_m_s2 as f64,
            u1_v,
            u2_n,
            energy_j: o.energy_j,
            ctrl,
            setpoint_m: None,
        }
    }
}

const PLANT_HEADER: &str =
    "t_s,x_m,theta_rad,xdot_m_s,thetadot_rad_s,tip_w_m,y1_m,y2_rad,y3_m_s2,u1_v,u2_n,energy_j";
const CTRL_HEADER: &str = ",x_ref_m,theta_ref_rad,y3_ref_m_s2,u_ad1,u_ad2,norm_m,norm_n";

/// Writes rows as CSV; controller columns are written when the first row has them.
/// Floats are written with Rust's shortest round-trip form, so the file holds the exact bits.
pub fn write<W: Write>(mut out: W, rows: &[Row]) -> std::io::Result<()> {
    let with_ctrl = rows.first().is_some_and(|r| r.ctrl.is_some());
    let with_setpoint = rows.first().is_some_and(|r| r.setpoint_m.is_some());
    writeln!(
        out,
        "{PLANT_HEADER}{}{}",
        if with_ctrl { CTRL_HEADER } else { "" },
        if with_setpoint {
            ",cart_setpoint_m"
        } else {
            ""
        }
    )?;
    for r in rows {
        write!(
            out,
            "{},{},{},{},{},{},{},{},{},{},{},{}",
            r.t_s,
            r.x_m,
            r.theta_rad,
            r.xdot_m_s,
            r.thetadot_rad_s,
            r.tip_w_m,
            r.y1_m,
            r.y2_rad,
            r.y3_m_s2,
            r.u1_v,
            r.u2_n,
            r.energy_j
        )?;
        if with_ctrl {
            let c = r.ctrl.unwrap_or_default();
            write!(
                out,
                ",{},{},{},{},{},{},{}",
                c.x_ref_m, c.theta_ref_rad, c.y3_ref_m_s2, c.u_ad1, c.u_ad2, c.norm_m, c.norm_n
            )?;
        }
        if with_setpoint {
            write!(out, ",{}", r.setpoint_m.unwrap_or(0.0))?;
        }
        writeln!(out)?;
    }
    Ok(())
}

/// Writes rows to `path`, creating its directory.
pub fn write_file(path: &std::path::Path, rows: &[Row]) -> anyhow::Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let f = std::io::BufWriter::new(std::fs::File::create(path)?);
    write(f, rows)?;
    Ok(())
}
