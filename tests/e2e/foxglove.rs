//! `xcav run --foxglove`: a real WebSocket client, speaking the Foxglove protocol, subscribes to
//! the plant state of a running realtime stack and receives its messages.

use crate::common;

use std::net::TcpListener;
use std::time::{Duration, Instant};

use crate::common::{text, Launcher, TempDir};
use tungstenite::client::IntoClientRequest;
use tungstenite::Message;

#[test]
fn a_websocket_client_receives_the_plant_state_live() {
    let dir = TempDir::new("foxglove");
    let domain = common::domain("foxglove");
    // On the realtime clock (live), time-shared: the viewer is under test, not scheduling.
    let stack = common::time_shared_stack(&dir, 8.0);
    // A port nobody uses.
    let port = TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let addr = format!("127.0.0.1:{port}");
    let launcher = Launcher::start(&[
        "run",
        stack.to_str().unwrap(),
        "--domain",
        &domain,
        "--quiet",
        &format!("--foxglove={addr}"),
    ]);
    let mut request = format!("ws://{addr}").into_client_request().unwrap();
    request
        .headers_mut()
        .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
    let t0 = Instant::now();
    let (mut ws, _) = loop {
        match tungstenite::connect(request.clone()) {
            Ok(c) => break c,
            Err(e) => {
                assert!(
                    t0.elapsed() < Duration::from_secs(20),
                    "no server at {addr}: {e}"
                );
                std::thread::sleep(Duration::from_millis(100));
            }
        }
    };
    if let tungstenite::stream::MaybeTlsStream::Plain(s) = ws.get_ref() {
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    }
    // The server advertises every topic of the contract with its JSON schema.
    let mut state_channel = None;
    let mut advertised = Vec::new();
    while state_channel.is_none() {
        let Message::Text(t) = ws.read().expect("an advertisement") else {
            continue;
        };
        let v: serde_json::Value = serde_json::from_str(&t).unwrap();
        if v["op"] == "advertise" {
            for ch in v["channels"].as_array().unwrap() {
                advertised.push(ch["topic"].as_str().unwrap().to_string());
                if ch["topic"] == shm_types::PLANT_STATE {
                    assert_eq!(ch["encoding"], "json");
                    assert_eq!(ch["schemaEncoding"], "jsonschema");
                    assert_eq!(
                        ch["schemaName"],
                        <shm_types::PlantState as shm_types::Message>::TYPE_NAME
                    );
                    state_channel = ch["id"].as_u64();
                }
            }
        }
    }
    let subscribe = serde_json::json!({
        "op": "subscribe",
        "subscriptions": [{"id": 7, "channelId": state_channel.unwrap()}],
    });
    ws.send(Message::Text(subscribe.to_string().into()))
        .unwrap();
    // Message data: opcode 1, subscription id (u32 LE), log time (u64 LE), the JSON payload.
    let mut ticks = Vec::new();
    while ticks.len() < 20 {
        if let Message::Binary(b) = ws.read().expect("message data") {
            assert_eq!(b[0], 1, "message data opcode");
            assert_eq!(u32::from_le_bytes(b[1..5].try_into().unwrap()), 7);
            let state: shm_types::PlantState =
                serde_json::from_slice(&b[13..]).expect("a PlantState");
            ticks.push(state.header.tick);
        }
    }
    assert!(ticks.windows(2).all(|w| w[1] > w[0]), "{ticks:?}");
    for s in shm_types::qos::services() {
        assert!(
            advertised.contains(&s.name),
            "{} advertised: {advertised:?}",
            s.name
        );
    }
    drop(ws);
    let out = launcher.finish(Duration::from_secs(60));
    assert!(out.status.success(), "the stack failed:\n{}", text(&out));
    common::assert_no_processes_left(&domain);
}
