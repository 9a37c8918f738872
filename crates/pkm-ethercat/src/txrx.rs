//! The master's frame transport: one thread that sends the frames ethercrab queues and hands
//! it the answers, over a raw socket, with one receive buffer allocated before the loop (so
//! that, once started, the transport allocates nothing: ethercrab's own std task allocates a
//! receive buffer at every wake-up).

use std::sync::Arc;
use std::task::{Wake, Waker};
use std::time::Duration;

use ethercrab::{PduRx, PduTx};

use crate::socket::{wait, EventFd, RawSocket};

/// Wakes the transport thread when ethercrab has a frame to send.
struct Wakeup(EventFd);

impl Wake for Wakeup {
    fn wake(self: Arc<Self>) {
        self.0.signal();
    }
    fn wake_by_ref(self: &Arc<Self>) {
        self.0.signal();
    }
}

/// The transport on `iface`, ready to run ([`Transport::run`]) on its own thread.
pub struct Transport<'sto> {
    sock: RawSocket,
    wake: Arc<Wakeup>,
    tx: PduTx<'sto>,
    rx: PduRx<'sto>,
    buf: Vec<u8>,
}

impl<'sto> Transport<'sto> {
    /// Opens the raw socket on `iface` (root or CAP_NET_RAW).
    pub fn open(iface: &str, tx: PduTx<'sto>, rx: PduRx<'sto>) -> std::io::Result<Self> {
        let sock = RawSocket::open(iface)?;
        let wake = Arc::new(Wakeup(EventFd::new()?));
        Ok(Transport {
            sock,
            wake,
            tx,
            rx,
            buf: vec![0; 2048],
        })
    }

    /// Sends the queued frames and receives the answers until ethercrab asks it to exit. A
    /// socket error (a link that went down) is not the end: the frames that get no answer
    /// time out in ethercrab, which counts them.
    pub fn run(mut self) {
        let waker = Waker::from(self.wake.clone());
        loop {
            self.tx.replace_waker(&waker);
            if self.tx.should_exit() {
                return;
            }
            let mut failed = false;
            while let Some(frame) = self.tx.next_sendable_frame() {
                let sock = &self.sock;
                let r = frame.send_blocking(|d| {
                    sock.send(d)
                        .map(|_| d.len())
                        .map_err(|_| ethercrab::error::Error::SendFrame)
                });
                if r.is_err() {
                    // the frame stays queued: sent again next time round
                    failed = true;
                    break;
                }
            }
            // an error of the wait (a signal) is a wake-up like any other
            let (readable, _) = wait(&self.sock, &self.wake.0, Duration::from_millis(50)).unwrap_or_default();
            self.wake.0.clear();
            if readable {
                loop {
                    match self.sock.try_recv(&mut self.buf) {
                        Ok(Some(n)) => {
                            // a frame that is not an answer to ours is ignored
                            let _ = self.rx.receive_frame(&self.buf[..n]);
                        }
                        Ok(None) => break,
                        Err(_) => {
                            failed = true;
                            break;
                        }
                    }
                }
            }
            if failed {
                // a link that is down: do not spin
                std::thread::sleep(Duration::from_millis(1));
            }
        }
    }
}
