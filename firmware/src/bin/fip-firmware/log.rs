//! defmt global logger over UART1 (feature `defmt`): rzcobs-framed defmt bytes, decoded on the
//! host with this image's table. Without the feature the log macros compile to nothing.

#[cfg(feature = "defmt")]
mod logger {
    use super::super::uart::Uart;
    use core::cell::UnsafeCell;
    use core::sync::atomic::{AtomicBool, Ordering};

    struct Shared(UnsafeCell<defmt::Encoder>);
    // SAFETY: only used between acquire and release, which `TAKEN` makes exclusive (one core,
    // interrupts off).
    unsafe impl Sync for Shared {}

    static ENCODER: Shared = Shared(UnsafeCell::new(defmt::Encoder::new()));
    static TAKEN: AtomicBool = AtomicBool::new(false);

    fn put(bytes: &[u8]) {
        Uart::log().put_all(bytes);
    }

    #[defmt::global_logger]
    struct Logger;

    // SAFETY: frames are not interleaved: `TAKEN` guards acquire..release.
    unsafe impl defmt::Logger for Logger {
        fn acquire() {
            if TAKEN.swap(true, Ordering::Acquire) {
                // Re-entered (a log inside a log): drop the inner one's bytes is not possible
                // here, so stop the run with a failure.
                cortex_m_semihosting::debug::exit(cortex_m_semihosting::debug::EXIT_FAILURE);
            }
            // SAFETY: exclusive, see above.
            unsafe { (*ENCODER.0.get()).start_frame(put) }
        }

        unsafe fn flush() {}

        unsafe fn release() {
            // SAFETY: exclusive, see above.
            unsafe { (*ENCODER.0.get()).end_frame(put) };
            TAKEN.store(false, Ordering::Release);
        }

        unsafe fn write(bytes: &[u8]) {
            // SAFETY: exclusive, see above.
            unsafe { (*ENCODER.0.get()).write(bytes, put) }
        }
    }
}

/// `defmt::info!` with the feature, nothing without.
macro_rules! log_info {
    ($($t:tt)*) => {
        #[cfg(feature = "defmt")]
        defmt::info!($($t)*);
    };
}

/// `defmt::warn!` with the feature, nothing without.
macro_rules! log_warn {
    ($($t:tt)*) => {
        #[cfg(feature = "defmt")]
        defmt::warn!($($t)*);
    };
}

pub(crate) use {log_info, log_warn};
