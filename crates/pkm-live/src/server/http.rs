//! Before the WebSocket handshake: a new connection's request head is read without consuming
//! it ([`TcpStream::peek`]); a WebSocket upgrade goes on to the handshake, any other request
//! is answered here as plain HTTP: the live page at `/` (when the session has one), 404
//! elsewhere, 401 without the token when the server has one. The page is written without
//! blocking the server's thread (a client that does not read it is dropped after the
//! handshake time).

use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::Arc;
use std::time::{Duration, Instant};

use super::handshake::same;

/// The largest request head read (larger: refused as a bad request).
pub(crate) const MAX_HEAD: usize = 8192;

/// A connection whose request head has not all arrived yet.
pub(crate) struct Sniffing {
    pub(crate) stream: TcpStream,
    pub(crate) peer: SocketAddr,
    pub(crate) since: Instant,
}

/// A plain HTTP answer being written.
pub(crate) struct Answer {
    stream: TcpStream,
    head: Vec<u8>,
    body: Arc<[u8]>,
    sent: usize,
    since: Instant,
}

/// What a look at a connection's first bytes found.
pub(crate) enum Sniffed {
    /// A WebSocket upgrade: on to the handshake (nothing consumed).
    WebSocket(Sniffing),
    /// Not all of the head yet.
    Waiting(Sniffing),
    /// A plain HTTP request, answered (its status code) by writing this.
    Http(u16, Answer),
    /// Closed, too large, or not HTTP: dropped.
    Bad,
}

fn find_head_end(b: &[u8]) -> Option<usize> {
    b.windows(4).position(|w| w == b"\r\n\r\n").map(|p| p + 4)
}

fn header<'a>(head: &'a str, name: &str) -> Option<&'a str> {
    head.lines().skip(1).find_map(|l| {
        let (k, v) = l.split_once(':')?;
        k.trim().eq_ignore_ascii_case(name).then(|| v.trim())
    })
}

/// Looks at `s`'s first bytes; `page` is the live page (none: 404), `token` the server's.
pub(crate) fn sniff(s: Sniffing, page: Option<&Arc<[u8]>>, token: Option<&str>, timeout: Duration) -> Sniffed {
    let mut buf = [0u8; MAX_HEAD];
    let n = match s.stream.peek(&mut buf) {
        Ok(0) => return Sniffed::Bad,
        Ok(n) => n,
        Err(e) if e.kind() == ErrorKind::WouldBlock => {
            return if s.since.elapsed() > timeout {
                Sniffed::Bad
            } else {
                Sniffed::Waiting(s)
            };
        }
        Err(_) => return Sniffed::Bad,
    };
    let Some(end) = find_head_end(&buf[..n]) else {
        return if n == MAX_HEAD || s.since.elapsed() > timeout {
            Sniffed::Bad
        } else {
            Sniffed::Waiting(s)
        };
    };
    let Ok(head) = std::str::from_utf8(&buf[..end]) else {
        return Sniffed::Bad;
    };
    if header(head, "upgrade").is_some_and(|v| v.eq_ignore_ascii_case("websocket")) {
        return Sniffed::WebSocket(s);
    }
    let mut line = head.lines().next().unwrap_or("").split(' ');
    let (method, target) = (line.next().unwrap_or(""), line.next().unwrap_or(""));
    if !line.next().is_some_and(|v| v.starts_with("HTTP/1.")) {
        return Sniffed::Bad;
    }
    // consume the head (the request has no body: GET and HEAD only)
    let mut stream = s.stream;
    let mut sink = vec![0u8; end];
    if stream.read_exact(&mut sink).is_err() {
        return Sniffed::Bad;
    }
    let (path, query) = target.split_once('?').unwrap_or((target, ""));
    let presented = header(head, "authorization")
        .and_then(|v| v.strip_prefix("Bearer "))
        .map(str::trim)
        .or_else(|| query.split('&').find_map(|kv| kv.strip_prefix("token=")));
    let (status, kind, body): (u16, &str, Arc<[u8]>) = if method != "GET" && method != "HEAD" {
        (405, "text/plain", Arc::from(&b"GET only\n"[..]))
    } else if token.is_some_and(|t| !presented.is_some_and(|p| same(p, t))) {
        (
            401,
            "text/plain",
            Arc::from(&b"a token is required: http://HOST:PORT/?token=TOKEN\n"[..]),
        )
    } else if path != "/" && path != "/index.html" {
        (404, "text/plain", Arc::from(&b"not found: the live page is at /\n"[..]))
    } else if let Some(p) = page {
        (200, "text/html; charset=utf-8", p.clone())
    } else {
        (
            404,
            "text/plain",
            Arc::from(&b"this server has no page: connect a Foxglove WebSocket client (foxglove.websocket.v1)\n"[..]),
        )
    };
    let reason = match status {
        200 => "OK",
        401 => "Unauthorized",
        404 => "Not Found",
        _ => "Method Not Allowed",
    };
    let head = format!(
        "HTTP/1.1 {status} {reason}\r\nContent-Type: {kind}\r\nContent-Length: {}\r\nCache-Control: no-store\r\nX-Content-Type-Options: nosniff\r\nConnection: close\r\n\r\n",
        body.len()
    )
    .into_bytes();
    let body = if method == "HEAD" { Arc::from(&b""[..]) } else { body };
    Sniffed::Http(
        status,
        Answer {
            stream,
            head,
            body,
            sent: 0,
            since: Instant::now(),
        },
    )
}

impl Answer {
    /// Writes what the socket takes; `Some(true)` when all is written, `Some(false)` when the
    /// client failed or did not read within `timeout`, `None` to go on later.
    pub(crate) fn advance(&mut self, timeout: Duration) -> Option<bool> {
        loop {
            let total = self.head.len() + self.body.len();
            if self.sent >= total {
                let _ = self.stream.flush();
                let _ = self.stream.shutdown(std::net::Shutdown::Write);
                return Some(true);
            }
            let chunk = if self.sent < self.head.len() {
                &self.head[self.sent..]
            } else {
                &self.body[self.sent - self.head.len()..]
            };
            match self.stream.write(chunk) {
                Ok(0) => return Some(false),
                Ok(n) => self.sent += n,
                Err(e) if e.kind() == ErrorKind::WouldBlock => {
                    return if self.since.elapsed() > timeout {
                        Some(false)
                    } else {
                        None
                    };
                }
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(_) => return Some(false),
            }
        }
    }
}
