//! The plant server's per-period hook (`pkm plant serve --live` / `--record`): every period
//! the plant integrates, its true state and timing, copied to an observer the caller gives
//! ([`PlantServer::set_observer`]; the `pkm-live` crate serves and records them). The
//! observer is called on the server's thread: it must neither block nor allocate (a ring that
//! drops and counts when full). Without one, the period does nothing more than before.

use pkm_control::JointState;
use pkm_model::Vector;
use pkm_rt::sys;

use crate::server::PlantServer;
use crate::server_state::{Mode, State};
pub use crate::server_state::{PlantTick, TickObserver};

/// The true state at a period's start and the torque applied, as the period saw them.
pub(crate) type Seen<const N: usize> = (Vector<N>, Vector<N>, Vector<N>, Vector<N>);

impl<const N: usize> PlantServer<'_, N> {
    /// Gives every period the plant integrates to `observer`, from the next [`PlantServer::run`].
    pub fn set_observer(&mut self, observer: Box<dyn TickObserver<N>>) {
        self.observer = Some(observer);
    }

    /// Runs a session without the socket, for the counting-allocator tests: `f` gets a
    /// function that integrates `n` periods, each with the torque `control` gives for the
    /// period's index and the last measurement (the held command), as the lockstep server does
    /// for each applied command, the observer on.
    #[doc(hidden)]
    pub fn with_session<R>(
        &mut self,
        control: &mut dyn FnMut(u64, &JointState<N>) -> Vector<N>,
        f: impl FnOnce(&mut dyn FnMut(usize)) -> R,
    ) -> R {
        let mut st = self.new_state();
        st.observer = self.observer.take();
        let mut sum = self.new_summary();
        let r = {
            let me = &*self;
            me.start_session(&mut st, &mut sum, 1, 0, me.addr, 0);
            let mut run = |n: usize| {
                for _ in 0..n {
                    st.held = control(st.tick, &st.meas);
                    me.tick(&mut st, &mut sum, &mut |_| {});
                }
            };
            f(&mut run)
        };
        self.observer = st.observer.take();
        r
    }

    /// The period just integrated (started at `t0`, monotonic ns) to the observer.
    pub(crate) fn notify(&self, st: &mut State<N>, cycle: u64, t: f64, t0: u64, seen: Option<Seen<N>>) {
        let Some((q, qd, x, tau)) = seen else { return };
        let now = sys::monotonic_ns();
        let period_ns = if self.cfg.lockstep || st.tick == 0 || st.last_tick_ns == 0 {
            0
        } else {
            t0.saturating_sub(st.last_tick_ns)
        };
        st.last_tick_ns = t0;
        let f = PlantTick {
            cycle,
            session: st.session.unwrap_or(0),
            tick: st.tick,
            t,
            braking: st.mode == Mode::Braking,
            q,
            qd,
            x,
            tau,
            lateness_ns: if self.cfg.lockstep { 0 } else { st.tick_late_ns },
            period_ns,
            step_ns: now.saturating_sub(t0),
        };
        if let Some(o) = st.observer.as_mut() {
            o.tick(&f);
        }
    }
}
