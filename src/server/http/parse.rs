//! The request body as a frame: multipart parts or a JSON document with base64 fields, each
//! bad field named; a body over the limit refused before it is kept.

use super::super::error::ApiError;
use super::super::pool::FrameInput;
use crate::api::Options;
use crate::frame::join_calib;
use axum::extract::{FromRequest, Multipart, Request};
use axum::http::{header, HeaderMap, StatusCode};
use base64::Engine;
use bytes::Bytes;

/// The parsed body: the three parts and the options.
pub(crate) struct Bundle {
    pub(crate) input: FrameInput,
    pub(crate) opts: Options,
}

/// JSON body: binary fields base64; calibration as KITTI text or as matrices.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct JsonBody {
    points: String,
    image: String,
    calib: CalibJson,
    /// A raw drive's `calib_velo_to_cam.txt` (with `calib_cam_to_cam.txt` as `calib`).
    #[serde(default)]
    calib_velo: Option<String>,
    #[serde(default)]
    options: Option<Options>,
}

#[derive(serde::Deserialize)]
#[serde(untagged)]
enum CalibJson {
    Text(String),
    Matrices {
        #[serde(rename = "P2")]
        p2: Vec<f64>,
        #[serde(rename = "R0_rect")]
        r0_rect: Vec<f64>,
        #[serde(rename = "Tr_velo_to_cam")]
        tr_velo_to_cam: Vec<f64>,
    },
}

fn b64(field: &str, s: &str) -> Result<Bytes, ApiError> {
    base64::engine::general_purpose::STANDARD
        .decode(s.trim())
        .map(Bytes::from)
        .map_err(|e| ApiError::bad(field, format!("invalid base64: {e}")))
}

/// JSON with the path of a wrong field in the error (`options.point_labels`, not just
/// "line 1 column 22").
fn from_json<T: serde::de::DeserializeOwned>(bytes: &[u8], what: &str) -> Result<T, ApiError> {
    let de = &mut serde_json::Deserializer::from_slice(bytes);
    serde_path_to_error::deserialize(de).map_err(
        |e: serde_path_to_error::Error<serde_json::Error>| {
            let path = e.path().to_string();
            // Broken or cut-off JSON is the document's fault, not the field's where it broke.
            let broken = e.inner().is_syntax() || e.inner().is_eof();
            let field = if broken || path == "." || path.is_empty() {
                what.to_string()
            } else if what == "body" {
                path
            } else {
                format!("{what}.{path}")
            };
            let e = e.into_inner();
            match what {
                "body" => ApiError::bad(field, format!("invalid JSON: {e}")),
                _ => ApiError::bad(field, format!("invalid {what} JSON: {e}")),
            }
        },
    )
}

fn parse_options(bytes: &[u8]) -> Result<Options, ApiError> {
    from_json(bytes, "options")
}

/// How far over the body limit a declared length may be and still be read (and dropped)
/// before the 413.
const DRAIN_SLACK: u64 = 16 << 20;

/// The body length the request declares (`Content-Length`), if any.
pub(super) fn declared_length(headers: &HeaderMap) -> Option<u64> {
    headers
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok()?.parse::<u64>().ok())
}

/// Reads and drops a refused request's body when its declared length is at most `max_body`
/// plus `DRAIN_SLACK` (memory stays flat), so the client, still writing it, reads the answer
/// instead of a reset; a far larger one is not read at all.
pub(super) async fn drain(req: Request, max_body: usize) {
    if declared_length(req.headers()).is_some_and(|n| n <= max_body as u64 + DRAIN_SLACK) {
        let mut data = req.into_body().into_data_stream();
        while let Some(Ok(_)) = futures::StreamExt::next(&mut data).await {}
    }
}

/// The body read timeout's error, else `other`.
fn body_error(e: &(dyn std::error::Error + 'static), timeout_ms: u64, other: ApiError) -> ApiError {
    if super::super::conn::is_body_timeout(e) {
        ApiError::BodyTimeout {
            after_ms: timeout_ms,
        }
    } else {
        other
    }
}

/// Parses the body; `timeout_ms` is the body read timeout, named when it ends the upload.
pub(crate) async fn bundle(
    req: Request,
    max_body: usize,
    timeout_ms: u64,
) -> Result<Bundle, ApiError> {
    // A declared length over the limit is refused before a byte of the body is kept.
    if let Some(n) = declared_length(req.headers()).filter(|&n| n > max_body as u64) {
        drain(req, max_body).await;
        return Err(ApiError::TooLarge {
            field: "body".into(),
            message: format!("{n} bytes exceeds the limit of {max_body}"),
        });
    }
    let ct = req
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .to_ascii_lowercase();
    if ct.starts_with("multipart/form-data") {
        multipart_bundle(req, timeout_ms).await
    } else if ct.starts_with("application/json") {
        json_bundle(req, max_body, timeout_ms).await
    } else {
        Err(ApiError::UnsupportedMediaType(format!(
            "content type {ct:?}: send multipart/form-data (parts points, image, calib, calib_velo, options) or application/json"
        )))
    }
}

/// The parts of a multipart body, each at most once.
#[derive(Default)]
struct Parts {
    points: Option<Bytes>,
    image: Option<Bytes>,
    calib: Option<Bytes>,
    calib_velo: Option<Bytes>,
    options: Option<Bytes>,
}

impl Parts {
    /// Keeps part `name`; an unknown or repeated part is an error naming it.
    fn put(&mut self, name: &str, data: Bytes) -> Result<(), ApiError> {
        let slot = match name {
            "points" => &mut self.points,
            "image" => &mut self.image,
            "calib" => &mut self.calib,
            "calib_velo" => &mut self.calib_velo,
            "options" => &mut self.options,
            other => {
                return Err(ApiError::bad(
                    other.to_string(),
                    "unknown part (expected points, image, calib, calib_velo, options)",
                ))
            }
        };
        if slot.replace(data).is_some() {
            return Err(ApiError::bad(name, "duplicated part"));
        }
        Ok(())
    }

    fn into_bundle(self) -> Result<Bundle, ApiError> {
        let need =
            |v: Option<Bytes>, name: &str| v.ok_or_else(|| ApiError::bad(name, "missing part"));
        let text = |v: Bytes, name: &str| {
            String::from_utf8(v.to_vec()).map_err(|_| ApiError::bad(name, "not UTF-8 text"))
        };
        let calib = text(need(self.calib, "calib")?, "calib")?;
        let calib_velo = self.calib_velo.map(|v| text(v, "calib_velo")).transpose()?;
        Ok(Bundle {
            input: FrameInput {
                points: need(self.points, "points")?,
                image: need(self.image, "image")?,
                calib: join_calib(calib, calib_velo),
            },
            opts: self
                .options
                .map(|o| parse_options(&o))
                .transpose()?
                .unwrap_or_default(),
        })
    }
}

async fn multipart_bundle(req: Request, timeout_ms: u64) -> Result<Bundle, ApiError> {
    let mut mp = Multipart::from_request(req, &())
        .await
        .map_err(|e| ApiError::bad("body", format!("bad multipart body: {e}")))?;
    let multipart_error = |e| multipart_error(e, timeout_ms);
    let mut parts = Parts::default();
    while let Some(field) = mp.next_field().await.map_err(multipart_error)? {
        let name = field.name().unwrap_or("").to_string();
        let data = field.bytes().await.map_err(multipart_error)?;
        parts.put(&name, data)?;
    }
    parts.into_bundle()
}

async fn json_bundle(req: Request, max_body: usize, timeout_ms: u64) -> Result<Bundle, ApiError> {
    // Bounded: a chunked body with no length stops at the limit too.
    let body = axum::body::to_bytes(req.into_body(), max_body)
        .await
        .map_err(|e| {
            let too_large = ApiError::TooLarge {
                field: "body".into(),
                message: format!("{e} (limit {max_body} bytes)"),
            };
            body_error(&e, timeout_ms, too_large)
        })?;
    let j: JsonBody = from_json(&body, "body")?;
    let calib = calib_text(j.calib)?;
    Ok(Bundle {
        input: FrameInput {
            points: b64("points", &j.points)?,
            image: b64("image", &j.image)?,
            calib: join_calib(calib, j.calib_velo),
        },
        opts: j.options.unwrap_or_default(),
    })
}

/// A JSON body's calibration as KITTI calib text.
fn calib_text(calib: CalibJson) -> Result<String, ApiError> {
    let (p2, r0_rect, tr_velo_to_cam) = match calib {
        CalibJson::Text(t) => return Ok(t),
        CalibJson::Matrices {
            p2,
            r0_rect,
            tr_velo_to_cam,
        } => (p2, r0_rect, tr_velo_to_cam),
    };
    let row = |name: &str, v: &[f64], n: usize| {
        if v.len() != n {
            return Err(ApiError::bad(
                format!("calib.{name}"),
                format!("expected {n} numbers, found {}", v.len()),
            ));
        }
        let numbers: Vec<String> = v.iter().map(|x| format!("{x:e}")).collect();
        Ok(format!("{name}: {}\n", numbers.join(" ")))
    };
    Ok(row("P2", &p2, 12)?
        + &row("R0_rect", &r0_rect, 9)?
        + &row("Tr_velo_to_cam", &tr_velo_to_cam, 12)?)
}

fn multipart_error(e: axum::extract::multipart::MultipartError, timeout_ms: u64) -> ApiError {
    let s = e.to_string();
    let other = if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
        ApiError::TooLarge {
            field: "body".into(),
            message: s,
        }
    } else {
        ApiError::bad("body", format!("bad multipart body: {s}"))
    };
    body_error(&e, timeout_ms, other)
}
