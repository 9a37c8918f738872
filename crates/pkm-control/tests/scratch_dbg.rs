//! scratch
mod common;
use common::*;
use pkm_control::JointState;
use pkm_model::Vector;
#[test]
fn dbg() {
    let robot = veloce();
    let traj = Trajectory::standard(&robot);
    let r0 = traj.reference(&robot, 0.3);
    for v in [-1e300, 1e300, 1e100, 1e200, 1e150] {
        let mut c = build_default(&robot, "slotine-li");
        let m = JointState {
            q: r0.q.add_scalar(v),
            qd: r0.qd,
        };
        let mut tau = Vector::<4>::zeros();
        for k in 0..3 {
            let res = c.step(0.0, &m, &r0, &mut tau);
            eprintln!(
                "{v:e} step {k}: {res:?} tau {:?} theta {:?} s {:?}",
                tau.as_slice(),
                c.estimates().unwrap().as_slice(),
                c.sliding_variable().unwrap().as_slice()
            );
        }
    }
}
