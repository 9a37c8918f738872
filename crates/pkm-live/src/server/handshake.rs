//! The WebSocket handshake's check: the subprotocol, and the token when one is set.

use std::sync::{Arc, Mutex};

use tungstenite::handshake::server::{ErrorResponse, Request, Response};

/// The subprotocol.
pub const SUBPROTOCOL: &str = "foxglove.websocket.v1";

#[derive(Clone, Copy, Debug)]
pub(crate) enum Refusal {
    Unauthorized,
    Subprotocol,
}

/// The handshake's check: the subprotocol, and the token when one is set.
pub(crate) struct Check {
    pub(crate) token: Option<String>,
    pub(crate) refusal: Arc<Mutex<Option<Refusal>>>,
}

fn token_of(req: &Request) -> Option<String> {
    if let Some(v) = req.headers().get("authorization").and_then(|v| v.to_str().ok()) {
        if let Some(t) = v.strip_prefix("Bearer ") {
            return Some(t.trim().to_string());
        }
    }
    req.uri()
        .query()
        .and_then(|q| q.split('&').find_map(|kv| kv.strip_prefix("token=")))
        .map(str::to_string)
}

/// Equal strings, in a time that does not depend on where they differ.
pub(crate) fn same(a: &str, b: &str) -> bool {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

impl tungstenite::handshake::server::Callback for Check {
    fn on_request(self, req: &Request, mut resp: Response) -> Result<Response, ErrorResponse> {
        let refuse = |why: Refusal, status: u16, text: &str| {
            *self.refusal.lock().unwrap_or_else(|e| e.into_inner()) = Some(why);
            let mut r = ErrorResponse::new(Some(text.to_string()));
            *r.status_mut() = tungstenite::http::StatusCode::from_u16(status).unwrap_or_default();
            r
        };
        if let Some(expected) = &self.token {
            if !token_of(req).is_some_and(|t| same(&t, expected)) {
                return Err(refuse(
                    Refusal::Unauthorized,
                    401,
                    "a token is required: ws://HOST:PORT/?token=TOKEN or `Authorization: Bearer TOKEN`",
                ));
            }
        }
        let offered = req
            .headers()
            .get_all("sec-websocket-protocol")
            .iter()
            .filter_map(|v| v.to_str().ok())
            .flat_map(|v| v.split(','))
            .any(|p| p.trim() == SUBPROTOCOL);
        if !offered {
            return Err(refuse(
                Refusal::Subprotocol,
                400,
                "this server speaks the foxglove.websocket.v1 subprotocol only",
            ));
        }
        resp.headers_mut().insert(
            "sec-websocket-protocol",
            tungstenite::http::HeaderValue::from_static(SUBPROTOCOL),
        );
        Ok(resp)
    }
}
