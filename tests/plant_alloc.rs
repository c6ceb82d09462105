//! The per-period path of the plant (sample, apply, advance, observe) does not allocate.

use fip_host_sim::plant::{Plant, PlantKind};
use fip_host_sim::Params;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);
thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if ARMED.with(|a| a.get()) {
            ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        }
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn a_control_period_does_not_allocate() {
    for (kind, modes) in [
        (PlantKind::Flexible, 3),
        (PlantKind::Flexible, 8),
        (PlantKind::Rigid, 3),
    ] {
        let mut p = Params::nominal();
        p.beam.modes = modes;
        p.sensors.accel_noise_m_s2 = 0.1;
        let mut plant = Plant::new(&p, kind).unwrap();
        plant.reset(0.1);
        ARMED.with(|a| a.set(true));
        for k in 0..500u32 {
            let s = plant.sample(k);
            plant.apply(1.0, 0.1 * s.y3_m_s2 as f64);
            plant.advance();
            std::hint::black_box(plant.observe());
        }
        ARMED.with(|a| a.set(false));
        assert_eq!(
            ALLOCATIONS.load(Ordering::SeqCst),
            0,
            "{kind:?} with {modes} modes allocated"
        );
    }
}
