//! The live page at the live address: a plain HTTP request for `/` gets the page (the same
//! bytes the session was given), other paths 404, other methods 405, and without the token
//! of a server that has one 401; WebSocket clients still connect on the same port and learn
//! the tuning's state from `serverInfo`; every answer is counted.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::Arc;
use std::time::Duration;

use pkm_live::{LiveConfig, LiveSession, RunInfo};
use pkm_model::AnyRobot;
use pkm_sim::live_page::live_page_html;
use pkm_sim::run::{load_robot, Prepared};
use serde_json::Value;
use tungstenite::client::IntoClientRequest;
use tungstenite::Message;

fn prepared() -> Prepared<4> {
    let (mut sc, base) = pkm_sim::scenario::load("paper-s1").unwrap();
    sc.duration = 0.01;
    match load_robot(&sc, base.as_deref()).unwrap() {
        AnyRobot::Four(r) => Prepared::new(*r, &sc, base.as_deref()).unwrap(),
        _ => unreachable!(),
    }
}

fn info(p: &Prepared<4>) -> RunInfo {
    let config = &p.scenario.controllers["Adaptive TSM"];
    RunInfo {
        scenario: p.scenario.name.clone(),
        scenario_toml: None,
        controller: "Adaptive TSM".into(),
        law: config.law().into(),
        gains: serde_json::to_value(config).unwrap(),
        rate_hz: 10_000,
        plant: "in-process simulation".into(),
    }
}

/// One HTTP/1.1 request; the status code, the headers (lower-case names) and the body.
fn http(addr: SocketAddr, request: &str) -> (u16, Vec<(String, String)>, Vec<u8>) {
    let mut t = TcpStream::connect(addr).unwrap();
    t.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
    t.write_all(request.as_bytes()).unwrap();
    let mut all = Vec::new();
    t.read_to_end(&mut all).unwrap();
    let end = all.windows(4).position(|w| w == b"\r\n\r\n").expect("a response head") + 4;
    let head = String::from_utf8(all[..end].to_vec()).unwrap();
    let mut lines = head.lines();
    let status: u16 = lines.next().unwrap().split(' ').nth(1).unwrap().parse().unwrap();
    let headers = lines
        .filter_map(|l| l.split_once(':'))
        .map(|(k, v)| (k.trim().to_ascii_lowercase(), v.trim().to_string()))
        .collect();
    (status, headers, all[end..].to_vec())
}

fn get(headers: &[(String, String)], name: &str) -> String {
    headers
        .iter()
        .find(|(k, _)| k == name)
        .map(|(_, v)| v.clone())
        .unwrap_or_default()
}

fn start(p: &Prepared<4>, page: Option<Arc<[u8]>>, token: Option<&str>) -> (pkm_rt::FrameSink<4>, LiveSession) {
    let cfg = LiveConfig {
        live: Some("127.0.0.1:0".into()),
        token: token.map(str::to_string),
        page,
        ..LiveConfig::default()
    };
    LiveSession::start(&cfg, &p.robot, &info(p)).unwrap()
}

#[test]
fn the_page_is_served_beside_the_protocol() {
    let p = prepared();
    let html = live_page_html("paper-s1 / Adaptive TSM", &p.robot.description).unwrap();
    let page: Arc<[u8]> = Arc::from(html.clone().into_bytes());
    let (sink, s) = start(&p, Some(page.clone()), None);
    let addr = s.address().unwrap();

    let (status, headers, body) = http(addr, "GET / HTTP/1.1\r\nHost: x\r\n\r\n");
    assert_eq!(status, 200);
    assert_eq!(get(&headers, "content-type"), "text/html; charset=utf-8");
    assert_eq!(get(&headers, "content-length"), page.len().to_string());
    assert_eq!(body, &page[..], "the page, byte for byte");
    assert!(html.contains("id=\"pkm-live-header\""));
    let (status, _, body) = http(addr, "GET /index.html?x=1 HTTP/1.1\r\n\r\n");
    assert_eq!((status, body.len()), (200, page.len()));
    let (status, headers, body) = http(addr, "HEAD / HTTP/1.1\r\n\r\n");
    assert_eq!(status, 200);
    assert_eq!(get(&headers, "content-length"), page.len().to_string());
    assert!(body.is_empty());
    let (status, _, body) = http(addr, "GET /../../etc/passwd HTTP/1.1\r\n\r\n");
    assert_eq!(status, 404);
    assert!(String::from_utf8_lossy(&body).contains("the live page is at /"));
    let (status, _, _) = http(addr, "POST / HTTP/1.1\r\nContent-Length: 0\r\n\r\n");
    assert_eq!(status, 405);

    // the protocol on the same port, with the tuning's state for the page's gain controls
    let mut req = format!("ws://{addr}/").into_client_request().unwrap();
    req.headers_mut()
        .insert("Sec-WebSocket-Protocol", "foxglove.websocket.v1".parse().unwrap());
    let stream = TcpStream::connect(addr).unwrap();
    stream.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
    let (mut ws, _) = tungstenite::client(req, stream).unwrap();
    let Message::Text(t) = ws.read().unwrap() else {
        panic!("serverInfo expected")
    };
    let info: Value = serde_json::from_str(&t).unwrap();
    assert_eq!(info["op"], "serverInfo");
    assert_eq!(info["metadata"]["tune"], "off", "{info}");
    assert_eq!(info["metadata"]["tuning_bounds"], "{}", "{info}");
    ws.close(None).unwrap();
    while ws.read().is_ok() {}

    drop(sink);
    let stats = s.finish().unwrap().server.unwrap();
    assert_eq!(stats.pages_served, 3, "{stats:?}");
    assert_eq!(stats.http_refused, 2, "{stats:?}");
    assert_eq!(stats.clients, 1, "{stats:?}");
}

#[test]
fn without_a_page_or_the_token_the_page_is_refused() {
    let p = prepared();
    let (sink, s) = start(&p, None, None);
    let (status, _, body) = http(s.address().unwrap(), "GET / HTTP/1.1\r\n\r\n");
    assert_eq!(status, 404);
    assert!(String::from_utf8_lossy(&body).contains("Foxglove WebSocket"));
    drop(sink);
    assert_eq!(s.finish().unwrap().server.unwrap().http_refused, 1);

    let page: Arc<[u8]> = Arc::from(&b"<!DOCTYPE html><p>page</p>"[..]);
    let (sink, s) = start(&p, Some(page.clone()), Some("s3cret-token"));
    let addr = s.address().unwrap();
    let (status, _, body) = http(addr, "GET / HTTP/1.1\r\n\r\n");
    assert_eq!(status, 401);
    assert!(String::from_utf8_lossy(&body).contains("?token="));
    assert_eq!(http(addr, "GET /?token=wrong-token HTTP/1.1\r\n\r\n").0, 401);
    let (status, _, body) = http(addr, "GET /?token=s3cret-token HTTP/1.1\r\n\r\n");
    assert_eq!((status, &body[..]), (200, &page[..]));
    let (status, _, _) = http(addr, "GET / HTTP/1.1\r\nAuthorization: Bearer s3cret-token\r\n\r\n");
    assert_eq!(status, 200);
    // a request head that never ends is dropped (counted), and does not stop the server
    let mut t = TcpStream::connect(addr).unwrap();
    t.write_all(&vec![b'A'; 9000]).unwrap();
    drop(t);
    assert_eq!(http(addr, "GET /?token=s3cret-token HTTP/1.1\r\n\r\n").0, 200);
    drop(sink);
    let stats = s.finish().unwrap().server.unwrap();
    assert_eq!(stats.pages_served, 3, "{stats:?}");
    assert_eq!(stats.disconnects.unauthorized, 2, "{stats:?}");
    assert_eq!(stats.disconnects.bad_handshake, 1, "{stats:?}");
}
