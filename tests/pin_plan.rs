//! The STM32F405RG pin plan (`fip_board_stm32f405::pins`) against ST's pin and
//! alternate-function data as the `stm32-metapac` crate ships it (stm32-data, generated from
//! ST's CubeMX database): every pin exists on the LQFP64 package, has the named peripheral
//! signal on the named alternate function, and is used once; docs/firmware.md shows the same
//! table. A plan with a pin moved to one without that function fails the check (shown below).

use fip_board_stm32f405::pins::{PinUse, LINK_TX, PLAN, U2_PWM};
use stm32_metapac::metadata::METADATA;

fn name(p: &PinUse) -> String {
    format!("P{}{}", p.port, p.pin)
}

/// What is wrong with `plan` by ST's data (empty: nothing).
fn check(plan: &[PinUse]) -> Vec<String> {
    let mut errors = Vec::new();
    for (i, p) in plan.iter().enumerate() {
        let pin = name(p);
        if !METADATA.pins.iter().any(|q| q.name == pin) {
            errors.push(format!(
                "{}: {pin} is not a pin of the {}",
                p.role, METADATA.name
            ));
        }
        if let Some(other) = plan[..i].iter().find(|q| name(q) == pin) {
            errors.push(format!("{}: {pin} is already {}", p.role, other.role));
        }
        if p.peripheral == "GPIO" {
            if p.af.is_some() {
                errors.push(format!(
                    "{}: a plain output has no alternate function",
                    p.role
                ));
            }
            continue;
        }
        let Some(per) = METADATA.peripherals.iter().find(|q| q.name == p.peripheral) else {
            errors.push(format!("{}: no peripheral {}", p.role, p.peripheral));
            continue;
        };
        let found = per
            .pins
            .iter()
            .any(|q| q.pin == pin && q.signal == p.signal && q.af == p.af);
        if !found {
            let offers: Vec<String> = per
                .pins
                .iter()
                .filter(|q| q.signal == p.signal)
                .map(|q| format!("{} (AF {:?})", q.pin, q.af))
                .collect();
            errors.push(format!(
                "{}: {pin} has no {} {} on AF {:?}; ST's data offers it on {}",
                p.role,
                p.peripheral,
                p.signal,
                p.af,
                offers.join(", ")
            ));
        }
    }
    errors
}

#[test]
fn the_plan_is_st_s() {
    assert_eq!(METADATA.name, "STM32F405RG");
    let errors = check(&PLAN);
    assert!(errors.is_empty(), "{}", errors.join("\n"));
    // The plan has what a rig needs: the link, two PWM outputs with their signs, two encoders
    // (two channels each) and the accelerometer.
    let count = |per: &str| PLAN.iter().filter(|p| p.peripheral == per).count();
    assert_eq!(count("USART1"), 2);
    assert_eq!((count("TIM3"), count("TIM4"), count("GPIO")), (1, 1, 2));
    assert_eq!((count("TIM1"), count("TIM8"), count("ADC1")), (2, 2, 1));
}

/// The check fails on a pin without that function, on a wrong AF, on a pin used twice and on a
/// pin the package does not have, naming each.
#[test]
fn the_check_fails_on_a_moved_pin() {
    let moved = |f: &dyn Fn(&mut PinUse)| {
        let mut plan = PLAN;
        let i = plan.iter().position(|p| p.role == LINK_TX.role).unwrap();
        f(&mut plan[i]);
        check(&plan)
    };
    // PA11 is USART1's CTS, not its TX.
    let e = moved(&|p| (p.port, p.pin) = ('A', 11));
    assert!(
        e.iter().any(|m| m.contains("PA11 has no USART1 TX")),
        "{e:?}"
    );
    // PB6 carries USART1 TX on AF7, not AF8.
    let e = moved(&|p| p.af = Some(8));
    assert!(
        e.iter()
            .any(|m| m.contains("PB6 has no USART1 TX on AF Some(8)")),
        "{e:?}"
    );
    // PB8 is u2's PWM: used twice.
    let e = moved(&|p| (p.port, p.pin) = (U2_PWM.port, U2_PWM.pin));
    assert!(
        e.iter().any(|m| m.contains("PB8 is already link TX")),
        "{e:?}"
    );
    // The LQFP64 has no port E.
    let e = moved(&|p| (p.port, p.pin) = ('E', 9));
    assert!(e.iter().any(|m| m.contains("PE9 is not a pin")), "{e:?}");
}

/// docs/firmware.md's pin table is the plan, row by row.
#[test]
fn the_docs_show_the_plan() {
    let doc = include_str!("../docs/firmware.md");
    let rows: Vec<&str> = doc
        .lines()
        .skip_while(|l| !l.starts_with("## Pin plan"))
        .skip_while(|l| !l.starts_with('|'))
        .take_while(|l| l.starts_with('|'))
        .skip(2) // the header and its rule
        .collect();
    let want: Vec<String> = PLAN
        .iter()
        .map(|p| {
            let function = match (p.peripheral, p.af) {
                ("GPIO", _) => "GPIO output".to_string(),
                (per, _) => format!("{per} {}", p.signal),
            };
            let af = match p.af {
                Some(n) => format!("AF{n}"),
                None if p.peripheral == "GPIO" => "-".into(),
                None => "analog".into(),
            };
            let state = if p.all_builds {
                "all builds"
            } else {
                "rig build"
            };
            format!("| {} | {} | {function} | {af} | {state} |", p.role, name(p))
        })
        .collect();
    assert_eq!(rows, want, "docs/firmware.md, \"Pin plan\"");
}
