//! The hello that binds a controller to its run.
//!
//! Before the first sample, the plant sends a hello ([`FLAG_HELLO`] sample): its session token
//! (64 random bits, given to the child it spawns as `--session`, or to `hil --attach` by the
//! user) and, in its [`WireSpec`], the controller it needs: mode, |u1| and |u2| limits and
//! [`crate::sim::link::coefficients_hash`] of the coefficients. The controller answers with its
//! own spec, or refuses ([`FLAG_REJECT`]) a session other than the one it was started for
//! ([`reason::WRONG_SESSION`]) or a spec it does not run ([`reason::SPEC_MISMATCH`]); the plant
//! compares the answer again and refuses ([`FLAG_REFUSED`]) a controller that does not match.
//! Both ends check, so neither trusts the other's comparison. After the hello every sample and
//! command carries the session: the controller answers only the session it accepted
//! ([`reason::NO_HELLO`] otherwise) and the plant takes only commands of its own session.

use super::frame::{
    reason, WireSpec, FLAG_HELLO, FLAG_REFUSED, FLAG_REJECT, ORIGIN_EXTERNAL, ORIGIN_FIRMWARE,
};
use crate::sim::link::ControllerSpec;
use fip_shared::ControllerMode;

impl WireSpec {
    /// The spec on the wire of `spec`, from a controller started for `bound` (or any run).
    pub fn of(spec: &ControllerSpec, bound: Option<u64>) -> Self {
        Self::from_parts(
            spec.mode,
            spec.config.u1_max_v,
            spec.config.u2_max_n,
            spec.coefficients_hash(),
            bound,
        )
    }

    /// The spec on the wire from its parts.
    pub fn from_parts(
        mode: ControllerMode,
        u1_max_v: f32,
        u2_max_n: f32,
        coefficients_hash: u64,
        bound: Option<u64>,
    ) -> Self {
        Self {
            bound_session: bound.unwrap_or(0),
            coefficients_hash,
            mode: mode as u32,
            u1_max_v_bits: u1_max_v.to_bits(),
            u2_max_n_bits: u2_max_n.to_bits(),
            origin: ORIGIN_FIRMWARE,
        }
    }

    /// The same spec asked from (or offered by) an external implementation.
    pub fn external(self) -> Self {
        Self {
            origin: ORIGIN_EXTERNAL,
            ..self
        }
    }

    /// The origin in words ("firmware", "external", or the raw number).
    pub fn origin_name(&self) -> String {
        match self.origin {
            ORIGIN_FIRMWARE => "firmware".into(),
            ORIGIN_EXTERNAL => "external".into(),
            o => format!("origin #{o}"),
        }
    }

    /// Whether an external controller declares its own law (coefficient hash 0), not a design.
    pub fn own_law(&self) -> bool {
        self.origin == ORIGIN_EXTERNAL && self.coefficients_hash == 0
    }

    /// The mode's name (or the raw number if unknown).
    pub fn mode_name(&self) -> String {
        ControllerMode::ALL
            .iter()
            .find(|m| **m as u32 == self.mode)
            .map_or_else(|| format!("mode #{}", self.mode), |m| m.name().to_string())
    }

    /// In words: "coordinated, |u1| <= 10 V, |u2| <= 1000 N, coefficients 0123.." (and
    /// "external" / "its own law" for an external controller).
    pub fn describe(&self) -> String {
        let coefficients = if self.own_law() {
            "its own law".to_string()
        } else {
            format!("coefficients {:016x}", self.coefficients_hash)
        };
        format!(
            "{}{}, |u1| <= {} V, |u2| <= {} N, {coefficients}",
            if self.origin == ORIGIN_FIRMWARE {
                String::new()
            } else {
                format!("{} ", self.origin_name())
            },
            self.mode_name(),
            f32::from_bits(self.u1_max_v_bits),
            f32::from_bits(self.u2_max_n_bits),
        )
    }

    /// What differs between the controller `wanted` and the one `offered` (None: they match).
    /// The bound session is not part of it (see [`session_refusal`]).
    pub fn mismatch(wanted: &WireSpec, offered: &WireSpec) -> Option<String> {
        let mut diffs = Vec::new();
        if wanted.mode != offered.mode {
            diffs.push(format!(
                "mode {} (this run needs {})",
                offered.mode_name(),
                wanted.mode_name()
            ));
        }
        if wanted.u1_max_v_bits != offered.u1_max_v_bits {
            diffs.push(format!(
                "|u1| limit {} V (this run needs {} V)",
                f32::from_bits(offered.u1_max_v_bits),
                f32::from_bits(wanted.u1_max_v_bits)
            ));
        }
        if wanted.u2_max_n_bits != offered.u2_max_n_bits {
            diffs.push(format!(
                "|u2| limit {} N (this run needs {} N)",
                f32::from_bits(offered.u2_max_n_bits),
                f32::from_bits(wanted.u2_max_n_bits)
            ));
        }
        if wanted.origin != offered.origin {
            diffs.push(match (wanted.origin, offered.origin) {
                (ORIGIN_FIRMWARE, ORIGIN_EXTERNAL) => "an external controller (this run needs \
                     the firmware's; pass --external to `hil --attach` to accept one)"
                    .to_string(),
                _ => format!(
                    "origin {} (this run needs {})",
                    offered.origin_name(),
                    wanted.origin_name()
                ),
            });
        }
        // An external controller's own law (hash 0) is not compared with the design.
        if wanted.coefficients_hash != offered.coefficients_hash && !offered.own_law() {
            diffs.push(format!(
                "coefficients {:016x} (this run needs {:016x})",
                offered.coefficients_hash, wanted.coefficients_hash
            ));
        }
        (!diffs.is_empty()).then(|| diffs.join(", "))
    }
}

/// The fields of `config` the hello cannot carry and that differ from the default: the wire
/// spec has the mode, the two output limits and the coefficients' hash, so a node started for
/// the run runs every other field at its default. A HIL link refuses a spec that sets any of
/// them (`ControllerLink::configure` keeps its word), naming them.
pub fn unsent_config_fields(config: &fip_firmware::Config) -> Vec<&'static str> {
    let d = fip_firmware::Config::default();
    let fip_firmware::Config {
        u1_max_v: _,
        u2_max_n: _,
        observer,
        guard,
        anti_windup,
        lqg_sees_applied_u1,
        coast_unmeasured,
    } = *config;
    let g = &d.guard;
    [
        ("observer", observer != d.observer),
        (
            "guard.y1_max_m",
            guard.y1_max_m.to_bits() != g.y1_max_m.to_bits(),
        ),
        (
            "guard.y2_max_rad",
            guard.y2_max_rad.to_bits() != g.y2_max_rad.to_bits(),
        ),
        (
            "guard.y3_max_m_s2",
            guard.y3_max_m_s2.to_bits() != g.y3_max_m_s2.to_bits(),
        ),
        (
            "guard.time_tolerance_us",
            guard.time_tolerance_us != g.time_tolerance_us,
        ),
        ("guard.hold_limit", guard.hold_limit != g.hold_limit),
        ("anti_windup", anti_windup != d.anti_windup),
        (
            "lqg_sees_applied_u1",
            lqg_sees_applied_u1 != d.lqg_sees_applied_u1,
        ),
        ("coast_unmeasured", coast_unmeasured != d.coast_unmeasured),
    ]
    .into_iter()
    .filter(|(_, differs)| *differs)
    .map(|(name, _)| name)
    .collect()
}

/// Whether a controller started for `bound` may serve the plant of `session`: None if it may,
/// else why not.
pub fn session_refusal(bound: u64, session: u64) -> Option<String> {
    (bound != 0 && bound != session).then(|| {
        format!(
            "it was started for session {}, this run is session {}",
            format_session(bound),
            format_session(session)
        )
    })
}

/// A fresh session token: 64 random bits, never 0 (0 means "any run").
pub fn new_session() -> u64 {
    rand::random::<u64>() | 1
}

/// The token as the CLI spells it (16 hex digits).
pub fn format_session(token: u64) -> String {
    format!("{token:016x}")
}

/// Parses `--session TOKEN` (hex, optionally `0x`-prefixed; not 0).
pub fn parse_session(s: &str) -> anyhow::Result<u64> {
    let digits = s.trim().trim_start_matches("0x");
    let v = u64::from_str_radix(digits, 16)
        .map_err(|e| anyhow::anyhow!("--session {s:?} is not a hex token: {e}"))?;
    anyhow::ensure!(v != 0, "--session 0 is reserved (it means any run)");
    Ok(v)
}

/// The plant's reading of a hello answer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum HelloVerdict {
    /// The controller matches: the run may start.
    Accepted,
    /// The controller refused the hello (reason in words), or does not match what it said.
    Refused(String),
}

/// Judges the answer `(flags, reason, offered)` of a controller (process `pid`) to the hello of
/// session `session` asking for `wanted`.
pub fn judge_answer(
    session: u64,
    wanted: &WireSpec,
    flags: u32,
    why: u32,
    offered: &WireSpec,
    pid: u32,
) -> HelloVerdict {
    debug_assert!(flags & FLAG_HELLO != 0);
    let who = format!("the controller (pid {pid}, {})", offered.describe());
    if flags & FLAG_REJECT != 0 {
        let detail = match why {
            reason::WRONG_SESSION => session_refusal(offered.bound_session, session)
                .unwrap_or_else(|| reason::describe(why).to_string()),
            reason::SPEC_MISMATCH => WireSpec::mismatch(wanted, offered)
                .unwrap_or_else(|| reason::describe(why).to_string()),
            _ => reason::describe(why).to_string(),
        };
        return HelloVerdict::Refused(format!("{who} refused this run: {detail}"));
    }
    if let Some(d) = session_refusal(offered.bound_session, session) {
        return HelloVerdict::Refused(format!("{who} belongs to another run: {d}"));
    }
    if let Some(d) = WireSpec::mismatch(wanted, offered) {
        return HelloVerdict::Refused(format!("{who} is not this run's controller: {d}"));
    }
    HelloVerdict::Accepted
}

/// The flag a plant puts on the sample that refuses a controller.
pub const REFUSAL_FLAGS: u32 = FLAG_HELLO | FLAG_REFUSED;

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(mode: ControllerMode, u1: f32) -> WireSpec {
        WireSpec::from_parts(mode, u1, 1000.0, 42, None)
    }

    #[test]
    fn every_part_of_the_spec_is_compared() {
        let a = spec(ControllerMode::Coordinated, 10.0);
        assert_eq!(WireSpec::mismatch(&a, &a), None);
        let m = WireSpec::mismatch(&a, &spec(ControllerMode::Lqg, 10.0)).unwrap();
        assert!(m.contains("mode lqg (this run needs coordinated)"), "{m}");
        assert!(WireSpec::mismatch(&a, &spec(ControllerMode::Coordinated, 32.0)).is_some());
        let mut b = a;
        b.u2_max_n_bits = 0.5f32.to_bits();
        assert!(WireSpec::mismatch(&a, &b).unwrap().contains("|u2|"));
        let mut c = a;
        c.coefficients_hash ^= 1;
        assert!(WireSpec::mismatch(&a, &c).unwrap().contains("coefficients"));
    }

    #[test]
    fn an_external_controller_is_accepted_only_when_asked() {
        let firmware = spec(ControllerMode::Lqg, 10.0);
        let external = firmware.external();
        let m = WireSpec::mismatch(&firmware, &external).unwrap();
        assert!(m.contains("--external"), "{m}");
        assert!(WireSpec::mismatch(&external, &firmware).is_some());
        assert_eq!(WireSpec::mismatch(&external, &external), None);
        // Its own law (hash 0) passes the coefficient check; another design does not.
        let mut own = external;
        own.coefficients_hash = 0;
        assert_eq!(WireSpec::mismatch(&external, &own), None);
        assert!(own.describe().contains("its own law"), "{}", own.describe());
        let mut other = external;
        other.coefficients_hash ^= 1;
        assert!(WireSpec::mismatch(&external, &other)
            .unwrap()
            .contains("coefficients"));
        // A firmware controller cannot claim hash 0 to skip the check.
        let mut zero = firmware;
        zero.coefficients_hash = 0;
        assert!(WireSpec::mismatch(&firmware, &zero).is_some());
    }

    #[test]
    fn a_bound_controller_serves_only_its_session() {
        assert_eq!(session_refusal(0, 7), None);
        assert_eq!(session_refusal(7, 7), None);
        assert!(session_refusal(7, 9).is_some());
        let a = spec(ControllerMode::Lqg, 10.0);
        let mut offered = a;
        offered.bound_session = 9;
        let v = judge_answer(7, &a, FLAG_HELLO, 0, &offered, 1);
        assert!(matches!(v, HelloVerdict::Refused(m) if m.contains("another run")));
        offered.bound_session = 7;
        assert_eq!(
            judge_answer(7, &a, FLAG_HELLO, 0, &offered, 1),
            HelloVerdict::Accepted
        );
    }

    #[test]
    fn every_config_field_the_hello_cannot_carry_is_named() {
        use fip_firmware::{AntiWindup, Config};
        let mut c = Config {
            u1_max_v: 10.0,
            u2_max_n: 0.5,
            ..Config::default()
        };
        assert!(unsent_config_fields(&c).is_empty(), "the limits travel");
        c.anti_windup = AntiWindup::Freeze;
        c.guard.hold_limit += 1;
        c.coast_unmeasured = !c.coast_unmeasured;
        assert_eq!(
            unsent_config_fields(&c),
            ["guard.hold_limit", "anti_windup", "coast_unmeasured"]
        );
    }

    #[test]
    fn session_tokens_parse_back() {
        let t = new_session();
        assert_ne!(t, 0);
        assert_eq!(parse_session(&format_session(t)).unwrap(), t);
        assert!(parse_session("0").is_err());
        assert!(parse_session("xyz").is_err());
    }
}
