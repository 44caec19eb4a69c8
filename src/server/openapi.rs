//! The API's OpenAPI 3 document, kept by hand in `openapi.json` beside the handlers; the tests
//! here hold it to the router's routes, the error type's statuses and the request options, and
//! `tests/server.rs` holds its schemas to a real result's fields.

use axum::http::header;
use axum::response::{IntoResponse, Response};

/// The document as served at `/openapi.json`.
pub const OPENAPI: &str = include_str!("openapi.json");

pub async fn serve() -> Response {
    ([(header::CONTENT_TYPE, "application/json")], OPENAPI).into_response()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::api::{Mode, Options};
    use crate::server::error::ApiError;
    use crate::server::http::routes;
    use std::collections::BTreeSet;

    fn doc() -> serde_json::Value {
        serde_json::from_str(OPENAPI).expect("openapi.json parses")
    }

    #[test]
    fn every_route_and_only_those_are_documented_with_their_method() {
        let doc = doc();
        let served: BTreeSet<(String, String)> = routes()
            .into_iter()
            .map(|(path, method, _)| (path.to_string(), method.as_str().to_lowercase()))
            .collect();
        let documented: BTreeSet<(String, String)> = doc["paths"]
            .as_object()
            .unwrap()
            .iter()
            .flat_map(|(path, ops)| {
                ops.as_object()
                    .unwrap()
                    .keys()
                    .map(move |m| (path.clone(), m.clone()))
            })
            .collect();
        assert_eq!(served, documented);
    }

    /// One of each variant; the match fails to compile when a variant is added.
    fn every_error() -> Vec<ApiError> {
        let all = vec![
            ApiError::BadRequest {
                field: "f".into(),
                message: "m".into(),
            },
            ApiError::Unprocessable {
                field: "f".into(),
                message: "m".into(),
            },
            ApiError::TooLarge {
                field: "f".into(),
                message: "m".into(),
            },
            ApiError::UnsupportedMediaType("m".into()),
            ApiError::Overloaded { retry_after_s: 1 },
            ApiError::OverShare {
                key: "k".into(),
                share: 1,
                retry_after_s: 1,
            },
            ApiError::Busy { retry_after_s: 1 },
            ApiError::NotReady("m".into()),
            ApiError::BodyTimeout { after_ms: 1 },
            ApiError::DeadlineExceeded("m".into()),
            ApiError::Internal("m".into()),
            ApiError::Unauthenticated("m".into()),
        ];
        for e in &all {
            match e {
                ApiError::BadRequest { .. }
                | ApiError::Unprocessable { .. }
                | ApiError::TooLarge { .. }
                | ApiError::UnsupportedMediaType(_)
                | ApiError::Overloaded { .. }
                | ApiError::OverShare { .. }
                | ApiError::Busy { .. }
                | ApiError::NotReady(_)
                | ApiError::BodyTimeout { .. }
                | ApiError::DeadlineExceeded(_)
                | ApiError::Internal(_)
                | ApiError::Unauthenticated(_) => {}
            }
        }
        all
    }

    #[test]
    fn every_error_status_is_documented_where_a_frame_is_sent() {
        let doc = doc();
        for path in ["/v1/detect", "/v1/render"] {
            let responses = &doc["paths"][path]["post"]["responses"];
            for e in every_error() {
                let status = e.status().as_u16().to_string();
                assert!(
                    responses.get(&status).is_some(),
                    "{path}: {status} ({e:?}) is not in openapi.json"
                );
            }
        }
    }

    #[test]
    fn the_options_schema_names_every_option() {
        let doc = doc();
        let documented: BTreeSet<String> = doc["components"]["schemas"]["Options"]["properties"]
            .as_object()
            .unwrap()
            .keys()
            .cloned()
            .collect();
        let every = Options {
            mode: Mode::Ryolo,
            gate: Some(true),
            point_labels: true,
            ..Options::default()
        };
        let sent: BTreeSet<String> = serde_json::to_value(every)
            .unwrap()
            .as_object()
            .unwrap()
            .keys()
            .cloned()
            .collect();
        assert_eq!(documented, sent);
    }
}
