//! How the command line spells the rigs' own choices: clap's [`ValueEnum`] for [`Wake`] and
//! [`Machine`] (the rig modules stay free of the command line; the names are theirs,
//! `Wake::name`, `Machine::name`).

use crate::hil::Wake;
use crate::pil::qemu::Machine;
use clap::builder::PossibleValue;
use clap::ValueEnum;

impl ValueEnum for Wake {
    fn value_variants<'a>() -> &'a [Self] {
        &[Wake::BusyPoll, Wake::Event]
    }

    fn to_possible_value(&self) -> Option<PossibleValue> {
        Some(PossibleValue::new(self.name()).help(match self {
            Wake::BusyPoll => {
                "Spin on the subscriber (one core per side stays busy), sleep-polling after 1 ms"
            }
            Wake::Event => "Block on an iceoryx2 event the sender notifies after each frame",
        }))
    }
}

impl ValueEnum for Machine {
    fn value_variants<'a>() -> &'a [Self] {
        &[Machine::Mps2An386, Machine::Stm32f405]
    }

    fn to_possible_value(&self) -> Option<PossibleValue> {
        Some(PossibleValue::new(self.name()).help(match self {
            Machine::Mps2An386 => {
                "mps2-an386 (Cortex-M4F, CMSDK UART; no control timer): the instruction-metering \
                 image"
            }
            Machine::Stm32f405 => {
                "netduinoplus2 (STM32F405): the RTIC image on its own 500 Hz TIM2"
            }
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_value_parses_back_by_its_name() {
        for w in Wake::value_variants() {
            assert_eq!(Wake::from_str(w.name(), false).unwrap(), *w);
        }
        for m in Machine::value_variants() {
            assert_eq!(Machine::from_str(m.name(), false).unwrap(), *m);
        }
    }
}
