//! Plant parameters: the nominal TOML shipped in the repo, optionally overridden key by key by a
//! user file. Unknown keys and non-physical values are refused with the key's name.

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The nominal plant, compiled in so the tools work from any directory.
pub const NOMINAL_TOML: &str = include_str!("../params/nominal.toml");

/// All plant parameters (SI units, named in the keys).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Gravitational acceleration g (m/s^2).
    pub gravity_m_s2: f64,
    /// The motor-driven cart.
    pub cart: Cart,
    /// The cart motor and the tip thruster.
    pub actuator: Actuator,
    /// The flexible beam.
    pub beam: Beam,
    /// The tip mass (payload).
    pub tip: Tip,
    /// Sensor models.
    pub sensors: Sensors,
    /// Travel and actuator limits.
    pub limits: Limits,
    /// Integration of the plant.
    pub integrator: Integrator,
}

/// The plant's fixed-step integrator (see `plant::integrator`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Integrator {
    /// The method.
    pub method: Method,
    /// Steps per 2 ms control period; 0 = chosen from the fastest linearised pole by the
    /// method's rule (`plant::integrator::auto_substeps`).
    pub substeps_per_period: usize,
}

/// An integration method of the plant.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Classical fourth-order Runge-Kutta (4 evaluations a step).
    Rk4,
    /// Dormand-Prince 5(4), first same as last (6 evaluations a step after the first).
    Dp5,
    /// Exponential RK of order 2 (ETD2RK): the plant linearised about upright propagated
    /// exactly, the nonlinear remainder explicitly (2 evaluations a step).
    Etd2,
    /// Exponential RK of order 4 (Cox-Matthews ETDRK4, 4 evaluations a step).
    Etd4,
}

/// The cart.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Cart {
    /// Equivalent cart mass m_c, rotor inertia included (kg).
    pub mass_kg: f64,
    /// Viscous friction Beq (N s/m).
    pub friction_ns_m: f64,
}

/// Actuators: F1 = a1 u1 - a2 xdot on the cart, F2 = ka u2 along -b2 at the tip.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Actuator {
    /// a1 (N/V).
    pub a1_n_per_v: f64,
    /// a2, the back-EMF damping (N s/m).
    pub a2_ns_m: f64,
    /// Thruster gain ka (N per unit u2).
    pub ka: f64,
}

/// The beam (uniform Euler-Bernoulli, clamped to the pivot hub).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Beam {
    /// Length L (m).
    pub length_m: f64,
    /// Mass per length rhoA (kg/m).
    pub mass_per_length_kg_m: f64,
    /// Bending stiffness EI (N m^2).
    pub ei_nm2: f64,
    /// Number of assumed modes retained.
    pub modes: usize,
    /// Modal damping ratio of each elastic mode.
    pub damping_ratio: f64,
    /// Hub rotary inertia Jh about the pivot (kg m^2).
    pub hub_inertia_kgm2: f64,
}

/// The tip mass.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Tip {
    /// Tip mass Mt (kg).
    pub mass_kg: f64,
    /// Tip rotary inertia Jt about its centre (kg m^2).
    pub inertia_kgm2: f64,
}

/// Sensor models.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sensors {
    /// Quantise y1 and y2 at the encoder resolutions.
    pub quantize: bool,
    /// Cart encoder resolution (m/count).
    pub cart_m_per_count: f64,
    /// Pendulum encoder resolution (rad/count).
    pub angle_rad_per_count: f64,
    /// Accelerometer white noise, 1 sigma (m/s^2).
    pub accel_noise_m_s2: f64,
    /// Seed of the noise generator.
    pub seed: u64,
    /// Add the gravity component -g sin(theta + beta) to y3.
    pub accel_senses_gravity: bool,
}

/// Limits of the rig.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Limits {
    /// Half the track travel (m): |x| beyond it is the end of the track.
    pub track_half_m: f64,
    /// Amplifier limit on u1 (V).
    pub u1_max_v: f64,
    /// Thruster limit on u2 (N).
    pub u2_max_n: f64,
}

/// The beam and tip taken as one rigid body about the pivot (beam elasticity neglected): the
/// constants of the rigid cart-pendulum that both the rigid plant and the controller design use.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RigidBody {
    /// Pendulum mass m_t = rhoA L + Mt (kg).
    pub mass_kg: f64,
    /// First moment about the pivot S0 = rhoA L^2/2 + Mt L (kg m).
    pub first_moment_kgm: f64,
    /// Inertia about the pivot I0 = rhoA L^3/3 + Mt L^2 + Jt + Jh (kg m^2).
    pub inertia_kgm2: f64,
}

/// Most sub-steps per period, automatic or given (`integrator.substeps_per_period`): what the
/// parameters may ask for and what the integrator refuses past (`plant::integrator`).
pub const MAX_SUBSTEPS: usize = 100_000;

impl Params {
    /// The rigid-body constants of beam plus tip about the pivot.
    pub fn rigid_body(&self) -> RigidBody {
        let (ra, l, mt) = (
            self.beam.mass_per_length_kg_m,
            self.beam.length_m,
            self.tip.mass_kg,
        );
        RigidBody {
            mass_kg: ra * l + mt,
            first_moment_kgm: ra * l * l / 2.0 + mt * l,
            inertia_kgm2: ra * l.powi(3) / 3.0
                + mt * l * l
                + self.tip.inertia_kgm2
                + self.beam.hub_inertia_kgm2,
        }
    }

    /// The nominal plant.
    pub fn nominal() -> Self {
        Self::from_toml_str("").expect("the shipped nominal.toml is valid")
    }

    /// The nominal plant with the keys of `path` overriding it.
    pub fn load(path: &Path) -> Result<Self> {
        Ok(Self::load_with_sha256(path)?.0)
    }

    /// [`Self::load`], with the SHA-256 of the file's bytes (64 hex digits): the file is read
    /// once, so the hash is of the very bytes parsed. Refuses anything but a regular file
    /// before opening it (a named pipe would block the open, a directory cannot be read).
    pub fn load_with_sha256(path: &Path) -> Result<(Self, String)> {
        use sha2::{Digest, Sha256};
        check_regular_file(path)?;
        let bytes = std::fs::read(path)
            .with_context(|| format!("cannot read parameter file {}", path.display()))?;
        let sha = crate::provenance::hex(&Sha256::digest(&bytes));
        let text = String::from_utf8(bytes)
            .map_err(|_| anyhow::anyhow!("parameter file {} is not UTF-8 text", path.display()))?;
        let params = Self::from_toml_str(&text)
            .with_context(|| format!("in parameter file {}", path.display()))?;
        Ok((params, sha))
    }

    /// The nominal plant, or the nominal plant overridden by `path` when given.
    pub fn load_or_nominal(path: Option<&Path>) -> Result<Self> {
        match path {
            Some(p) => Self::load(p),
            None => Ok(Self::nominal()),
        }
    }

    /// The nominal plant with the keys in `overrides` (TOML text) replacing its own.
    pub fn from_toml_str(overrides: &str) -> Result<Self> {
        let mut base: toml::Table = NOMINAL_TOML.parse().context("nominal.toml")?;
        let user: toml::Table = overrides.parse().context("not valid TOML")?;
        merge(&mut base, user, "")?;
        let params: Params = toml::Value::Table(base)
            .try_into()
            .map_err(|e: toml::de::Error| anyhow::anyhow!("{}", e.message()))?;
        params.validate()?;
        Ok(params)
    }

    /// The parameters as TOML text (same structure as the file).
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("plain data serialises")
    }

    /// Refuses non-physical values, naming the key.
    pub fn validate(&self) -> Result<()> {
        let positive = [
            ("gravity_m_s2", self.gravity_m_s2),
            ("cart.mass_kg", self.cart.mass_kg),
            ("actuator.a1_n_per_v", self.actuator.a1_n_per_v),
            ("actuator.ka", self.actuator.ka),
            ("beam.length_m", self.beam.length_m),
            ("beam.mass_per_length_kg_m", self.beam.mass_per_length_kg_m),
            ("beam.ei_nm2", self.beam.ei_nm2),
            ("sensors.cart_m_per_count", self.sensors.cart_m_per_count),
            (
                "sensors.angle_rad_per_count",
                self.sensors.angle_rad_per_count,
            ),
            ("limits.track_half_m", self.limits.track_half_m),
            ("limits.u1_max_v", self.limits.u1_max_v),
            ("limits.u2_max_n", self.limits.u2_max_n),
        ];
        for (key, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                bail!("{key} = {v} is not physical: it must be finite and > 0");
            }
        }
        let non_negative = [
            ("cart.friction_ns_m", self.cart.friction_ns_m),
            ("actuator.a2_ns_m", self.actuator.a2_ns_m),
            ("beam.damping_ratio", self.beam.damping_ratio),
            ("beam.hub_inertia_kgm2", self.beam.hub_inertia_kgm2),
            ("tip.mass_kg", self.tip.mass_kg),
            ("tip.inertia_kgm2", self.tip.inertia_kgm2),
            ("sensors.accel_noise_m_s2", self.sensors.accel_noise_m_s2),
        ];
        for (key, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                bail!("{key} = {v} is not physical: it must be finite and >= 0");
            }
        }
        if self.beam.damping_ratio >= 1.0 {
            bail!(
                "beam.damping_ratio = {} must be below 1",
                self.beam.damping_ratio
            );
        }
        let max = MAX_SUBSTEPS;
        if self.integrator.substeps_per_period > max {
            bail!(
                "integrator.substeps_per_period = {} must be at most {max} (0 = automatic)",
                self.integrator.substeps_per_period
            );
        }
        if !(1..=8).contains(&self.beam.modes) {
            bail!("beam.modes = {} must be between 1 and 8", self.beam.modes);
        }
        Ok(())
    }
}

/// Refuses a parameter path that is not a regular file (after symlinks), naming what it is,
/// without opening it.
pub fn check_regular_file(path: &Path) -> Result<()> {
    use std::os::unix::fs::FileTypeExt;
    let meta = std::fs::metadata(path)
        .with_context(|| format!("--params {}: cannot stat the file", path.display()))?;
    let ft = meta.file_type();
    if ft.is_file() {
        return Ok(());
    }
    let what = if ft.is_dir() {
        "a directory"
    } else if ft.is_fifo() {
        "a named pipe"
    } else if ft.is_socket() {
        "a socket"
    } else if ft.is_char_device() || ft.is_block_device() {
        "a device"
    } else {
        "not a regular file"
    };
    bail!(
        "--params {} is {what}: a parameter file must be a regular file",
        path.display()
    )
}

/// Recursively lays `user` over `base`, refusing keys the nominal file does not have.
fn merge(base: &mut toml::Table, user: toml::Table, prefix: &str) -> Result<()> {
    for (key, value) in user {
        let name = if prefix.is_empty() {
            key.clone()
        } else {
            format!("{prefix}.{key}")
        };
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(u)) => merge(b, u, &name)?,
            (Some(toml::Value::Table(_)), _) => bail!("{name} must be a table"),
            (Some(slot), v) => {
                // Every integer key of the set is unsigned (counts, the seed): a negative one is
                // refused here naming the key (the deserializer's message names only the type).
                if let (toml::Value::Integer(_), toml::Value::Integer(i)) = (&*slot, &v) {
                    if *i < 0 {
                        bail!("{name} = {i} must not be negative (an unsigned integer)");
                    }
                }
                if std::mem::discriminant(slot) != std::mem::discriminant(&v)
                    && !matches!(
                        (&*slot, &v),
                        (toml::Value::Float(_), toml::Value::Integer(_))
                    )
                {
                    bail!("{name} has the wrong type: expected {}", slot.type_str());
                }
                *slot = match (&*slot, v) {
                    (toml::Value::Float(_), toml::Value::Integer(i)) => {
                        toml::Value::Float(i as f64)
                    }
                    (_, v) => v,
                };
            }
            (None, _) => bail!("unknown key {name}"),
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nominal_loads() {
        let p = Params::nominal();
        assert_eq!(p.beam.modes, 3);
        assert_eq!(p.actuator.a1_n_per_v, 1.72);
    }

    #[test]
    fn override_replaces_one_key() {
        let p = Params::from_toml_str("[beam]\nei_nm2 = 3\n").unwrap();
        assert_eq!(p.beam.ei_nm2, 3.0);
        assert_eq!(p.beam.length_m, 0.6);
    }

    #[test]
    fn unknown_key_is_named() {
        let e = Params::from_toml_str("[beam]\nstiffness = 3\n").unwrap_err();
        assert!(format!("{e:#}").contains("beam.stiffness"), "{e:#}");
    }

    #[test]
    fn non_physical_values_are_named() {
        for (text, key) in [
            ("[cart]\nmass_kg = -1.0\n", "cart.mass_kg"),
            ("[beam]\nlength_m = 0.0\n", "beam.length_m"),
            ("[beam]\nei_nm2 = nan\n", "beam.ei_nm2"),
            ("gravity_m_s2 = inf\n", "gravity_m_s2"),
        ] {
            let e = Params::from_toml_str(text).unwrap_err();
            assert!(format!("{e:#}").contains(key), "{text}: {e:#}");
        }
    }

    #[test]
    fn integrator_method_is_read_and_checked() {
        assert_eq!(Params::nominal().integrator.method, Method::Rk4);
        let p = Params::from_toml_str("[integrator]\nmethod = \"etd4\"\nsubsteps_per_period = 3\n")
            .unwrap();
        assert_eq!(p.integrator.method, Method::Etd4);
        assert_eq!(p.integrator.substeps_per_period, 3);
        let e = Params::from_toml_str("[integrator]\nmethod = \"euler\"\n").unwrap_err();
        assert!(format!("{e:#}").contains("euler"), "{e:#}");
    }

    #[test]
    fn negative_unsigned_keys_are_named() {
        for key in [
            "beam.modes",
            "sensors.seed",
            "integrator.substeps_per_period",
        ] {
            let (table, k) = key.split_once('.').unwrap();
            let e = Params::from_toml_str(&format!("[{table}]\n{k} = -1\n")).unwrap_err();
            let msg = format!("{e:#}");
            assert!(
                msg.contains(key) && msg.contains("negative"),
                "{key}: {msg}"
            );
        }
    }

    #[test]
    fn a_parameter_path_must_be_a_regular_file() {
        let dir = std::env::temp_dir().join(format!("fip-params-kind-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let e = Params::load(&dir).unwrap_err();
        assert!(format!("{e:#}").contains("a directory"), "{e:#}");
        let fifo = dir.join("pipe.toml");
        let _ = std::fs::remove_file(&fifo);
        let made = std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap();
        assert!(made.success());
        // Would block forever in open(2) if it were opened.
        let e = Params::load(&fifo).unwrap_err();
        assert!(format!("{e:#}").contains("a named pipe"), "{e:#}");
        let file = dir.join("ok.toml");
        std::fs::write(&file, "[beam]\nei_nm2 = 2.5\n").unwrap();
        let (p, sha) = Params::load_with_sha256(&file).unwrap();
        assert_eq!(p.beam.ei_nm2, 2.5);
        // `printf '[beam]\nei_nm2 = 2.5\n' | sha256sum`
        assert_eq!(
            sha,
            "715e96f8a4bd328f04872a7221a0439012174dd3b5a8ddb4e9eaa078cf51e539"
        );
        std::fs::write(&file, "[beam]\nei_nm2 = 2.5 \n").unwrap();
        assert_ne!(Params::load_with_sha256(&file).unwrap().1, sha);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn wrong_type_is_named() {
        let e = Params::from_toml_str("[beam]\nmodes = \"three\"\n").unwrap_err();
        assert!(format!("{e:#}").contains("beam.modes"), "{e:#}");
    }
}
