//! The view's HTTP side (axum on the caller's tokio runtime), on 127.0.0.1 only:
//!
//! - `GET /`: the page, self-contained (inline CSS, JS and SVG; it loads nothing else);
//! - `GET /stream`: server-sent events, one JSON message each (see `msg`), from the [`Hub`];
//!   at most [`super::hub::MAX_VIEWERS`] at once, others get 503.
//!
//! A stream's body is produced only as fast as the browser reads it: a browser that stops
//! reading stops its [`Viewer`] being polled, which costs the rest nothing (see `hub`).

use std::convert::Infallible;
use std::sync::Arc;
use std::time::Duration;

use axum::extract::State;
use axum::http::{header, StatusCode};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::Router;
use tokio::net::TcpListener;

use super::hub::{Hub, Viewer};

/// The page: the HTML and CSS, then the script inline.
pub const PAGE: &str = concat!(
    include_str!("assets/live.html"),
    "<script>\n",
    include_str!("assets/live.js"),
    "</script>\n</body>\n</html>\n"
);

/// A comment line this often keeps idle connections (and proxies) from timing out.
const KEEP_ALIVE: Duration = Duration::from_secs(10);

/// The routes, over `hub`.
pub fn router(hub: Arc<Hub>) -> Router {
    Router::new().route("/", get(page)).route("/stream", get(stream)).with_state(hub)
}

/// Serves until the hub stops (the streams end with it), then closes.
pub async fn serve(listener: TcpListener, hub: Arc<Hub>) {
    let stopped = {
        let hub = hub.clone();
        async move { hub.stopped().await }
    };
    if let Err(e) = axum::serve(listener, router(hub)).with_graceful_shutdown(stopped).await {
        tracing::warn!(error = %e, "the live view's HTTP server stopped");
    }
}

async fn page() -> Response {
    let headers =
        [(header::CONTENT_TYPE, "text/html; charset=utf-8"), (header::CACHE_CONTROL, "no-store")];
    (headers, PAGE).into_response()
}

async fn stream(State(hub): State<Arc<Hub>>) -> Response {
    let Some(viewer) = hub.viewer() else {
        return (StatusCode::SERVICE_UNAVAILABLE, "too many viewers of this race\n")
            .into_response();
    };
    let events = futures_util::stream::unfold(viewer, |mut v: Viewer| async move {
        let m = v.next().await?;
        Some((Ok::<_, Infallible>(Event::default().data(&*m)), v))
    });
    let mut response =
        Sse::new(events).keep_alive(KeepAlive::new().interval(KEEP_ALIVE)).into_response();
    response
        .headers_mut()
        .insert(header::CACHE_CONTROL, header::HeaderValue::from_static("no-store"));
    response
}
