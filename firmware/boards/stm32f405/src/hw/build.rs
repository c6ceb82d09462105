//! Which build an image is, named by a symbol the runner (`firmware/run`) looks for in the ELF:
//! `FIP_BUILD_QEMU_NETDUINOPLUS2` (feature `qemu`) or `FIP_BUILD_SILICON_STM32F405RG`. One byte
//! of flash, read once at start-up ([`mark`]) so that the linker keeps it.

/// The build's marker.
#[cfg(feature = "qemu")]
#[no_mangle]
pub static FIP_BUILD_QEMU_NETDUINOPLUS2: u8 = 1;

/// The build's marker.
#[cfg(not(feature = "qemu"))]
#[no_mangle]
pub static FIP_BUILD_SILICON_STM32F405RG: u8 = 1;

/// Reads the marker (a volatile read: the symbol stays in the image).
pub fn mark() -> u8 {
    #[cfg(feature = "qemu")]
    let m = &FIP_BUILD_QEMU_NETDUINOPLUS2;
    #[cfg(not(feature = "qemu"))]
    let m = &FIP_BUILD_SILICON_STM32F405RG;
    // SAFETY: a read of an immutable static through a valid reference.
    unsafe { core::ptr::read_volatile(m) }
}
