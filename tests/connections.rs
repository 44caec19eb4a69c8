//! Connections under hostile clients, against the real server on loopback ports: silent and
//! stalled connections are closed after the read timeouts, open connections are capped across
//! both listeners, and gRPC bodies count against the same in-flight byte budget as HTTP ones.
//! After each, a good request is answered.

mod common;
#[path = "common/server.rs"]
mod srv;

use ryolo::proto::ryolo_client::RyoloClient;
use ryolo::proto::DetectRequest;
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

fn addr(url: &str) -> String {
    url.trim_start_matches("http://").to_string()
}

/// Reads until the server closes the connection (or 5 s pass); what it sent and when it closed.
async fn read_until_closed(s: &mut TcpStream) -> (String, Duration) {
    let t0 = Instant::now();
    let mut got = Vec::new();
    let mut buf = [0u8; 4096];
    while t0.elapsed() < Duration::from_secs(5) {
        match tokio::time::timeout(Duration::from_secs(5), s.read(&mut buf)).await {
            Ok(Ok(0)) | Ok(Err(_)) | Err(_) => break,
            Ok(Ok(n)) => got.extend_from_slice(&buf[..n]),
        }
    }
    (String::from_utf8_lossy(&got).into_owned(), t0.elapsed())
}

fn grpc_request(a: &common::Assets, id: &str) -> DetectRequest {
    let (points, image, calib) = a.bytes(id);
    DetectRequest {
        frame_id: id.into(),
        points,
        image,
        calib,
        ..Default::default()
    }
}

/// A connection that sends nothing, one that sends half a header, and one that sends its
/// header and the start of a body are each closed once the 400 ms timeouts pass (the body
/// one with a 408 naming the body); a silent gRPC connection too.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn silent_and_stalled_connections_are_closed() {
    let Some(a) = common::assets() else { return };
    let mut cfg = srv::config(&a, 1, 4, 8 << 20);
    cfg.conn.header_read_timeout_ms = 400;
    cfg.conn.body_read_timeout_ms = 400;
    let server = srv::start_with(cfg).await;
    let timed_out = |what: &str, took: Duration| {
        assert!(
            took >= Duration::from_millis(300) && took < Duration::from_secs(3),
            "{what}: closed after {took:?}, expected about 400 ms"
        );
    };

    let mut silent = TcpStream::connect(addr(&server.http)).await.unwrap();
    let (_, took) = read_until_closed(&mut silent).await;
    timed_out("silent HTTP connection", took);

    let mut half = TcpStream::connect(addr(&server.http)).await.unwrap();
    half.write_all(b"POST /v1/detect HTTP/1.1\r\nHost: x\r\n")
        .await
        .unwrap();
    let (_, took) = read_until_closed(&mut half).await;
    timed_out("half a header", took);

    let mut body = srv::stalled_upload(&server.http, 3_000_000, b"--X\r\n").await;
    let (text, took) = read_until_closed(&mut body).await;
    timed_out("stalled body", took);
    assert!(text.starts_with("HTTP/1.1 408"), "{text}");
    assert!(text.contains("\"code\":\"body_timeout\""), "{text}");
    assert!(text.contains("\"field\":\"body\""), "{text}");
    assert!(
        text.contains("400 ms"),
        "the message names the timeout: {text}"
    );

    let mut grpc = TcpStream::connect(addr(&server.grpc)).await.unwrap();
    let (_, took) = read_until_closed(&mut grpc).await;
    timed_out("silent gRPC connection", took);

    srv::detect_ok(&a, &server.http).await;
    let mut g = grpc_client(&server.grpc).await;
    g.detect(grpc_request(&a, "000008")).await.unwrap();
    let m = srv::metrics_text(&server.http).await;
    assert!(
        m.contains("ryolo_rejections_total{reason=\"body_timeout\"} 1"),
        "{m}"
    );
    server.stop().await;
}

/// With `max_connections` 4, four idle connections fill the cap: a fifth HTTP connection
/// reads a 503 and is closed, a gRPC one is closed unanswered; once two idle ones close,
/// requests on both listeners are answered.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn open_connections_are_capped_across_listeners() {
    let Some(a) = common::assets() else { return };
    let mut cfg = srv::config(&a, 1, 4, 8 << 20);
    cfg.conn.max_connections = 4;
    let server = srv::start_with(cfg).await;
    // start_with's readiness probe used a connection: let it go.
    let mut idle = Vec::new();
    for i in 0..4 {
        let url = if i % 2 == 0 {
            &server.http
        } else {
            &server.grpc
        };
        let mut tries = 0;
        loop {
            let mut s = TcpStream::connect(addr(url)).await.unwrap();
            // A slot is taken unless the server answers 503 or closes at once (an HTTP/2
            // server may greet with its settings).
            let mut b = [0u8; 16];
            let refused =
                match tokio::time::timeout(Duration::from_millis(200), s.read(&mut b)).await {
                    Err(_) => false,
                    Ok(Ok(n)) => n == 0 || b[..n].starts_with(b"HTTP/1.1 503"),
                    Ok(Err(_)) => true,
                };
            if !refused {
                idle.push(s);
                break;
            }
            tries += 1;
            assert!(tries < 50, "slot {i} never freed");
        }
    }
    let mut fifth = TcpStream::connect(addr(&server.http)).await.unwrap();
    let (text, took) = read_until_closed(&mut fifth).await;
    assert!(
        took < Duration::from_secs(1),
        "refused at once, took {took:?}"
    );
    assert!(text.starts_with("HTTP/1.1 503"), "{text}");
    assert!(text.contains("Retry-After: 1"), "{text}");
    assert!(text.contains("max_connections"), "{text}");
    let mut sixth = TcpStream::connect(addr(&server.grpc)).await.unwrap();
    let (text, took) = read_until_closed(&mut sixth).await;
    assert!(
        took < Duration::from_secs(1),
        "refused at once, took {took:?}"
    );
    assert_eq!(text, "", "a gRPC client gets no HTTP/1 text");

    idle.truncate(2);
    tokio::time::sleep(Duration::from_millis(200)).await;
    srv::detect_ok(&a, &server.http).await;
    let mut g = grpc_client(&server.grpc).await;
    g.detect(grpc_request(&a, "000008")).await.unwrap();
    let m = srv::metrics_text(&server.http).await;
    for front in ["http", "grpc"] {
        let line = format!("ryolo_connections_refused_total{{front=\"{front}\"}} ");
        let n: u64 = m
            .lines()
            .find_map(|l| l.strip_prefix(&line))
            .and_then(|v| v.trim().parse().ok())
            .unwrap_or_else(|| panic!("{line} missing:\n{m}"));
        assert!(n >= 1, "{front} refusals counted: {n}");
    }
    // The two idle ones left, plus the two clients of this test.
    assert!(m.contains("ryolo_connections{front=\"http\"}"), "{m}");
    drop(idle);
    server.stop().await;
}

/// gRPC bodies draw on the same in-flight budget as HTTP uploads: with two stalled 3 MB HTTP
/// uploads holding 6 of 7 MiB, a 2.9 MB gRPC frame is UNAVAILABLE (ryolo-status 503); with
/// them gone, three such frames one after another (unary, then in one stream) are answered,
/// so each message's bytes come back when it is answered.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn grpc_bodies_count_against_the_inflight_budget() {
    let Some(a) = common::assets() else { return };
    let (server, stalled) = srv::start_with_budget_held(&a, b"--X\r\n").await;
    let mut g = grpc_client(&server.grpc).await;
    let e = g
        .detect(grpc_request(&a, "000008"))
        .await
        .expect_err("over the budget");
    assert_eq!(e.code(), tonic::Code::Unavailable, "{e:?}");
    assert_eq!(e.metadata().get("ryolo-status").unwrap(), "503");
    drop(stalled);
    tokio::time::sleep(Duration::from_millis(300)).await;

    for _ in 0..3 {
        let r = g.detect(grpc_request(&a, "000008")).await.unwrap();
        assert!(!r.get_ref().objects.is_empty());
    }
    let (tx, mut answers) = open_stream(&mut g).await;
    for i in 0..3 {
        // One frame at a time: the next is sent after the last was answered.
        tx.send(grpc_request(&a, "000008")).await.unwrap();
        let r = answers.message().await.unwrap().expect("an answer");
        assert!(r.error.is_none(), "frame {i}: {:?}", r.error);
    }
    drop(tx);
    server.stop().await;
}

/// With a 400 ms body read timeout, a DetectStream that rests 800 ms between frames (its
/// client waiting, say) is still answered; one that stalls inside a message (a 5-byte gRPC
/// prefix declaring 100 kB, then 10 bytes) is ended with DEADLINE_EXCEEDED naming the 400 ms,
/// and the server answers the next request.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn grpc_streams_may_rest_between_messages_not_inside_one() {
    let Some(a) = common::assets() else { return };
    let mut cfg = srv::config(&a, 1, 4, 8 << 20);
    cfg.conn.body_read_timeout_ms = 400;
    let server = srv::start_with(cfg).await;
    let mut g = grpc_client(&server.grpc).await;
    let (tx, mut answers) = open_stream(&mut g).await;
    for i in 0..2 {
        tx.send(grpc_request(&a, "000008")).await.unwrap();
        let r = answers.message().await.unwrap().expect("an answer");
        assert!(r.error.is_none(), "frame {i}: {:?}", r.error);
        tokio::time::sleep(Duration::from_millis(800)).await;
    }
    drop(tx);

    let tcp = TcpStream::connect(addr(&server.grpc)).await.unwrap();
    let (h2c, conn) = h2::client::handshake(tcp).await.unwrap();
    tokio::spawn(conn);
    let req = axum::http::Request::builder()
        .method("POST")
        .uri(format!("{}/ryolo.v1.Ryolo/DetectStream", server.grpc))
        .header("content-type", "application/grpc")
        .header("te", "trailers")
        .body(())
        .unwrap();
    let (resp, mut send) = h2c.ready().await.unwrap().send_request(req, false).unwrap();
    let mut part = vec![0u8];
    part.extend_from_slice(&100_000u32.to_be_bytes());
    part.extend_from_slice(&[0u8; 10]);
    send.send_data(part.into(), false).unwrap();
    let t0 = Instant::now();
    let trailers = tokio::time::timeout(Duration::from_secs(3), async {
        let mut body = resp.await.unwrap().into_body();
        while body.data().await.is_some() {}
        body.trailers().await.unwrap().expect("trailers")
    })
    .await
    .expect("the stalled message is ended within 3 s");
    assert!(
        t0.elapsed() >= Duration::from_millis(300),
        "{:?}",
        t0.elapsed()
    );
    assert_eq!(trailers.get("grpc-status").unwrap(), "4", "{trailers:?}");
    let message = trailers.get("grpc-message").unwrap().to_str().unwrap();
    assert!(message.contains("400"), "{message}");

    let r = g.detect(grpc_request(&a, "000008")).await.unwrap();
    assert!(!r.get_ref().objects.is_empty());
    server.stop().await;
}

/// A gRPC client that takes whole results (with their point labels).
async fn grpc_client(url: &str) -> RyoloClient<tonic::transport::Channel> {
    RyoloClient::connect(url.to_string())
        .await
        .unwrap()
        .max_decoding_message_size(64 << 20)
}

/// A DetectStream fed one frame at a time through the sender.
async fn open_stream(
    g: &mut RyoloClient<tonic::transport::Channel>,
) -> (
    tokio::sync::mpsc::Sender<DetectRequest>,
    tonic::Streaming<ryolo::proto::DetectResponse>,
) {
    let (tx, rx) = tokio::sync::mpsc::channel(1);
    let answers = g
        .detect_stream(tokio_stream_of(rx))
        .await
        .unwrap()
        .into_inner();
    (tx, answers)
}

fn tokio_stream_of(
    mut rx: tokio::sync::mpsc::Receiver<DetectRequest>,
) -> impl futures::Stream<Item = DetectRequest> {
    futures::stream::poll_fn(move |cx| rx.poll_recv(cx))
}
