//! The per-tick calls (`step`, `kinematics`, `site_jacobian`, `Arm` accessors) do not allocate
//! on the Rust side: a counting global allocator sees no allocation on this thread while they run.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use mimic_sim::panda::{Arm, JacobianScratch, Matrix6x7, Vector7};
use mimic_sim::{forward, kinematics, scene_path, step, Data, Model};

struct Counting;

thread_local! {
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}

// SAFETY: delegates to the system allocator; only adds a thread-local counter (no allocation).
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        System.alloc(layout)
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        System.dealloc(ptr, layout)
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        System.realloc(ptr, layout, new_size)
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocs() -> usize {
    ALLOCS.with(|c| c.get())
}

#[test]
fn per_tick_calls_do_not_allocate() {
    let m = Model::from_xml(scene_path("place").expect("place")).expect("load");
    let mut d = Data::new(&m).expect("data");
    d.reset_keyframe(&m, "home").expect("home");
    forward(&m, &mut d).expect("forward");
    let arm = Arm::new(&m).expect("arm");
    let mut scratch = JacobianScratch::new(&m);
    let tcp = m.site("tcp").expect("tcp");
    let mut jacp = vec![0.0; 3 * m.nv()];
    let mut jacr = vec![0.0; 3 * m.nv()];
    let mut jac = Matrix6x7::zeros();
    let target = Vector7::from(mimic_sim::panda::HOME_Q);
    let mut scratch_data = Data::new(&m).expect("data");

    let before = allocs();
    let mut sum = 0.0;
    for _ in 0..500 {
        let q = arm.q(&d);
        arm.set_ctrl(&mut d, &target);
        arm.set_gripper(&mut d, 0.04);
        arm.compensate_gravity(&mut d);
        step(&m, &mut d).expect("step");
        kinematics(&m, &mut d);
        d.site_jacobian(&m, tcp, &mut jacp, &mut jacr).expect("jac");
        arm.tcp_jacobian(&m, &mut d, &mut scratch, &mut jac)
            .expect("jac");
        let (p, r) = arm.tcp_pose(&d);
        let (p_at, _) = arm.tcp_pose_at(&m, &mut scratch_data, &target);
        d.clear_warmstart();
        sum += p.z
            + p_at.z
            + r.w
            + q[0]
            + jac[(0, 0)]
            + d.warnings().total() as f64
            + d.contacts() as f64;
    }
    let after = allocs();
    assert!(sum.is_finite());
    assert_eq!(after - before, 0, "allocations during 500 ticks");
    // The counter works: allocating is seen.
    let v: Vec<u8> = Vec::with_capacity(16);
    assert!(allocs() > after && v.capacity() >= 16);
}
