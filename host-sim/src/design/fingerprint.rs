//! The fingerprint of a design: SHA-256 over the firmware's f32 coefficients, in one fixed
//! order. summary.json names a run's design by it (`coefficients_sha256`), both ends of a HIL
//! link compare its first 64 bits in the hello ([`coefficients_hash`]), and `host-sim design
//! --json` prints it beside the values so that a foreign controller can recompute it.

use fip_firmware::Coefficients;

/// SHA-256 of a coefficient set: the one fingerprint of a controller's design, recorded in
/// summary.json (`coefficients_sha256`) and, cut to 64 bits ([`coefficients_hash`]), compared
/// by both ends of a HIL link. Hashed in a fixed order, each value's bits little-endian: the
/// period (f32, then the u64 of us), then the blocks as `Coefficients` declares them (lqg,
/// reference, accel, observer, adaptation, integral), each block's fields as declared, each
/// matrix in nalgebra's column-major storage order. The destructuring below is exhaustive, so a
/// field added to the set does not compile until it is hashed.
pub fn coefficients_sha256(c: &Coefficients) -> [u8; 32] {
    use fip_firmware::{accel_loop, adaptation, error_observer, integral, lqg, reference_model};
    use sha2::{Digest, Sha256};
    let Coefficients {
        period_s,
        period_us,
        lqg,
        reference,
        accel,
        observer,
        adaptation,
        integral,
    } = c;
    let lqg::LqgCoeffs { k, l, acl } = lqg;
    let reference_model::ReferenceCoeffs {
        acl: r_acl,
        k: r_k,
        c3,
        d3_u1,
    } = reference;
    let accel_loop::AccelCoeffs { a, b, ka } = accel;
    let error_observer::ObserverCoeffs {
        ad,
        bd,
        l: o_l,
        training_t,
    } = observer;
    let adaptation::AdaptationCoeffs {
        gamma_m,
        gamma_n,
        sigma_k,
        dt_s,
        m_max,
        n_max,
    } = adaptation;
    let integral::IntegralCoeffs {
        gain,
        leak,
        dt_s: i_dt_s,
        u_max,
    } = integral;
    let blocks: [&[f32]; 14] = [
        k.as_slice(),
        l.as_slice(),
        acl.as_slice(),
        r_acl.as_slice(),
        r_k.as_slice(),
        c3.as_slice(),
        &[*d3_u1],
        &[*a, *b, *ka],
        ad.as_slice(),
        bd.as_slice(),
        o_l.as_slice(),
        training_t.as_slice(),
        &[*gamma_m, *gamma_n, *sigma_k, *dt_s, *m_max, *n_max],
        &[*gain, *leak, *i_dt_s, *u_max],
    ];
    let mut h = Sha256::new();
    h.update(period_s.to_bits().to_le_bytes());
    h.update(period_us.to_le_bytes());
    for block in blocks {
        for v in block {
            h.update(v.to_bits().to_le_bytes());
        }
    }
    h.finalize().into()
}

/// [`coefficients_sha256`] as 64 lower-case hex digits.
pub fn coefficients_sha256_hex(c: &Coefficients) -> String {
    crate::provenance::hex(&coefficients_sha256(c))
}

/// The hash both ends of a link compare to know they run the same coefficients: the first 8
/// bytes (big-endian) of [`coefficients_sha256`], so the handshake and summary.json name a
/// design by the same fingerprint (the hex of this is the first 16 digits of
/// `coefficients_sha256`).
pub fn coefficients_hash(c: &Coefficients) -> u64 {
    let d = coefficients_sha256(c);
    u64::from_be_bytes(d[..8].try_into().expect("8 bytes"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_coefficients_hash_sees_one_bit_of_one_coefficient() {
        let a = fip_firmware::coefficients::COEFFICIENTS;
        let mut b = a;
        b.period_s = f32::from_bits(b.period_s.to_bits() ^ 1);
        assert_ne!(coefficients_hash(&a), coefficients_hash(&b));
    }

    /// The hash is of the values alone: the coefficients designed now for the nominal plant
    /// (built apart from the compiled-in constant, equal to it bit for bit) hash alike, as the
    /// handshake between a node and a plant that designed its own controller needs. (The value
    /// itself is pinned by tests/protocol_layout.rs against the one docs/protocol.md states.)
    #[test]
    fn equal_coefficients_built_apart_hash_alike() {
        use crate::design::{codegen, Design, DesignConfig};
        let design = Design::new(&crate::Params::nominal(), &DesignConfig::default()).unwrap();
        let built = codegen::coefficients(&design);
        let shipped = fip_firmware::coefficients::COEFFICIENTS;
        assert_eq!(built, shipped);
        assert_eq!(coefficients_hash(&built), coefficients_hash(&shipped));
        assert_eq!(coefficients_sha256(&built), coefficients_sha256(&shipped));
    }

    #[test]
    fn the_sha256_sees_one_bit_of_any_block_and_the_handshake_hash_is_its_prefix() {
        let a = fip_firmware::coefficients::COEFFICIENTS;
        let base = coefficients_sha256_hex(&a);
        assert_eq!(base.len(), 64);
        assert_eq!(format!("{:016x}", coefficients_hash(&a)), base[..16]);
        let flip = |v: &mut f32| *v = f32::from_bits(v.to_bits() ^ 1);
        let mut variants = Vec::new();
        let mut b = a;
        flip(&mut b.lqg.l[(3, 1)]);
        variants.push(b);
        let mut b = a;
        flip(&mut b.observer.training_t[(1, 8)]);
        variants.push(b);
        let mut b = a;
        flip(&mut b.integral.u_max);
        variants.push(b);
        let mut b = a;
        b.period_us += 1;
        variants.push(b);
        for v in variants {
            assert_ne!(coefficients_sha256_hex(&v), base);
        }
        // Two entries swapped: the order counts.
        let mut b = a;
        let (x, y) = (b.lqg.k[(0, 0)], b.lqg.k[(0, 1)]);
        b.lqg.k[(0, 0)] = y;
        b.lqg.k[(0, 1)] = x;
        assert_ne!(coefficients_sha256_hex(&b), base);
    }
}
