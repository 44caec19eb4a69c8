//! What is sent and to whom: the frames, the client for either protocol, one request and its
//! outcome.

use crate::{Args, Protocol};
use ryolo::api::Options;
use ryolo::client::ClientError;
use ryolo::proto::ryolo_client::RyoloClient;
use std::time::Duration;

pub(crate) struct Frame {
    pub points: Vec<u8>,
    pub image: Vec<u8>,
    pub calib: String,
}

pub(crate) fn load_frames(dir: &std::path::Path, n: usize) -> anyhow::Result<Vec<Frame>> {
    let root = if dir.join("velodyne").is_dir() {
        dir.to_path_buf()
    } else {
        dir.join("training")
    };
    let mut ids: Vec<String> = std::fs::read_dir(root.join("velodyne"))?
        .filter_map(|e| e.ok()?.path().file_stem()?.to_str().map(String::from))
        .collect();
    ids.sort();
    ids.truncate(n.max(1));
    ids.iter()
        .map(|id| {
            Ok(Frame {
                points: std::fs::read(root.join("velodyne").join(format!("{id}.bin")))?,
                image: std::fs::read(root.join("image_2").join(format!("{id}.png")))?,
                calib: std::fs::read_to_string(root.join("calib").join(format!("{id}.txt")))?,
            })
        })
        .collect()
}

/// What one request ended as.
pub(crate) enum Outcome {
    Ok { timings: Vec<(String, f64)> },
    Status(u16),
    Error(String),
}

pub(crate) async fn send(client: &Client, frame: &Frame, args: &Args) -> Outcome {
    let r = match client {
        Client::Http(c) => {
            let bundle = ryolo::client::FrameBytes {
                points: &frame.points,
                image: &frame.image,
                calib: &frame.calib,
            };
            let opts = Options {
                mode: args.mode.parse().unwrap_or_default(),
                ..Options::default()
            };
            match c.detect(&bundle, &opts).await {
                Ok(r) => Ok(r
                    .timings_ms
                    .stages()
                    .iter()
                    .map(|(k, v)| (k.to_string(), *v))
                    .collect()),
                Err(ClientError::Server { status, .. }) => Err(Outcome::Status(status)),
                Err(e) => Err(Outcome::Error(e.to_string())),
            }
        }
        Client::Grpc(c) => {
            let mut c = c.clone();
            let mut req = tonic::Request::new(ryolo::proto::DetectRequest {
                frame_id: String::new(),
                points: frame.points.clone(),
                image: frame.image.clone(),
                calib: frame.calib.clone(),
                calib_velo: String::new(),
                options: Some(ryolo::proto::Options {
                    mode: args.mode.clone(),
                    ..Default::default()
                }),
            });
            req.set_timeout(Duration::from_millis(args.timeout_ms));
            if let Some(v) = args
                .api_key
                .as_deref()
                .and_then(ryolo::client::bearer_metadata)
            {
                req.metadata_mut().insert("authorization", v);
            }
            match c.detect(req).await {
                Ok(r) => Ok(r.into_inner().timings_ms.into_iter().collect()),
                Err(s) => Err(match s.code() {
                    tonic::Code::ResourceExhausted => Outcome::Status(429),
                    tonic::Code::DeadlineExceeded => Outcome::Status(504),
                    tonic::Code::Unavailable => Outcome::Status(503),
                    tonic::Code::InvalidArgument => Outcome::Status(400),
                    tonic::Code::Internal => Outcome::Status(500),
                    tonic::Code::Unauthenticated => Outcome::Status(401),
                    _ => Outcome::Error(s.to_string()),
                }),
            }
        }
    };
    match r {
        Ok(timings) => Outcome::Ok { timings },
        Err(o) => o,
    }
}

#[derive(Clone)]
pub(crate) enum Client {
    Http(ryolo::client::HttpClient),
    Grpc(RyoloClient<tonic::transport::Channel>),
}

pub(crate) fn is_loopback(url: &str) -> bool {
    let host = url
        .split("://")
        .nth(1)
        .unwrap_or(url)
        .split(['/', ':'])
        .next()
        .unwrap_or("");
    let host = if url.contains("://[") { "::1" } else { host };
    host == "localhost"
        || host
            .parse::<std::net::IpAddr>()
            .map(|ip| ip.is_loopback())
            .unwrap_or(false)
}

/// The client for the target: HTTP without retries (a 429 is a result to count, not
/// something to hide), or a gRPC channel.
pub(crate) async fn connect(args: &Args) -> anyhow::Result<Client> {
    Ok(match args.protocol {
        Protocol::Http => {
            let mut c = ryolo::client::HttpClient::new(&args.url);
            c.retries = 0;
            c.api_key = args.api_key.clone();
            c.timeout = Duration::from_millis(args.timeout_ms);
            Client::Http(c)
        }
        Protocol::Grpc => Client::Grpc(
            RyoloClient::connect(args.url.clone())
                .await?
                .max_decoding_message_size(64 << 20),
        ),
    })
}
