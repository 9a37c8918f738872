//! A new connection, up to a connected client: accepted (within the client limit), its first
//! bytes looked at ([`super::http`]: the live page, or on to the WebSocket handshake), the
//! handshake ([`super::handshake`]: the subprotocol and the token) finished without blocking
//! the server's thread, or the connection refused and the reason counted.

use std::io::ErrorKind;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use tungstenite::handshake::HandshakeError;

use super::handshake::{Check, Refusal};
use super::http::{self, Sniffed, Sniffing};
use super::{Pending, Server};

impl Server {
    pub(super) fn accept(&mut self) -> bool {
        let mut any = false;
        loop {
            match self.listener.accept() {
                Ok((stream, peer)) => {
                    any = true;
                    let open = self.clients.len() + self.pending.len() + self.sniffing.len() + self.answers.len();
                    if open >= self.limits.max_clients {
                        self.stats.disconnects.too_many_clients += 1;
                        continue;
                    }
                    if stream.set_nonblocking(true).is_err() {
                        self.stats.disconnects.io_error += 1;
                        continue;
                    }
                    let _ = stream.set_nodelay(true);
                    self.sniffing.push(Sniffing {
                        stream,
                        peer,
                        since: Instant::now(),
                    });
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(_) => break,
            }
        }
        any
    }

    /// The new connections whose first bytes have arrived: a WebSocket upgrade goes to the
    /// handshake, a plain HTTP request is answered (the page); the answers being written.
    pub(super) fn sniff_all(&mut self) -> bool {
        let mut any = false;
        let timeout = self.limits.handshake_timeout;
        for s in std::mem::take(&mut self.sniffing) {
            match http::sniff(s, self.page.as_ref(), self.token.as_deref(), timeout) {
                Sniffed::Waiting(s) => self.sniffing.push(s),
                Sniffed::WebSocket(s) => {
                    any = true;
                    self.handshake(s)
                }
                Sniffed::Http(status, a) => {
                    any = true;
                    match status {
                        200 => self.stats.pages_served += 1,
                        401 => self.stats.disconnects.unauthorized += 1,
                        _ => self.stats.http_refused += 1,
                    }
                    self.answers.push(a)
                }
                Sniffed::Bad => {
                    any = true;
                    self.stats.disconnects.bad_handshake += 1
                }
            }
        }
        let mut i = 0;
        while i < self.answers.len() {
            match self.answers[i].advance(timeout) {
                None => i += 1,
                Some(done) => {
                    any = true;
                    if !done {
                        self.stats.disconnects.not_reading += 1;
                    }
                    self.answers.swap_remove(i);
                }
            }
        }
        any
    }

    /// Starts the WebSocket handshake of a connection that asked for it.
    fn handshake(&mut self, s: Sniffing) {
        let refusal = Arc::new(Mutex::new(None));
        let check = Check {
            token: self.token.clone(),
            refusal: refusal.clone(),
        };
        match tungstenite::accept_hdr_with_config(s.stream, check, Some(self.ws_config)) {
            Ok(ws) => self.connected(ws, Some(s.peer)),
            Err(HandshakeError::Interrupted(mid)) => self.pending.push(Pending {
                peer: Some(s.peer),
                mid: Some(mid),
                since: s.since,
                refusal,
            }),
            Err(HandshakeError::Failure(_)) => self.refused(&refusal),
        }
    }

    fn refused(&mut self, refusal: &Arc<Mutex<Option<Refusal>>>) {
        let why = *refusal.lock().unwrap_or_else(|e| e.into_inner());
        match why {
            Some(Refusal::Unauthorized) => self.stats.disconnects.unauthorized += 1,
            Some(Refusal::Subprotocol) => self.stats.disconnects.wrong_subprotocol += 1,
            None => self.stats.disconnects.bad_handshake += 1,
        }
    }

    pub(super) fn handshakes(&mut self) -> bool {
        let mut any = false;
        let pending = std::mem::take(&mut self.pending);
        for mut p in pending {
            let Some(mid) = p.mid.take() else { continue };
            match mid.handshake() {
                Ok(ws) => {
                    any = true;
                    self.connected(ws, p.peer)
                }
                Err(HandshakeError::Interrupted(mid)) => {
                    if p.since.elapsed() > self.limits.handshake_timeout {
                        self.stats.disconnects.bad_handshake += 1;
                    } else {
                        p.mid = Some(mid);
                        self.pending.push(p);
                    }
                }
                Err(HandshakeError::Failure(_)) => {
                    any = true;
                    self.refused(&p.refusal)
                }
            }
        }
        any
    }
}
