//! The page's HTTP server and its WebSocket, on a thread of its own with a single-threaded
//! tokio runtime: whatever the viewers do, the plant threads never wait for it.
//!
//! Routes: `/` (the page), `/app.js`, `/style.css`, `/vendor/*` (three.js, uPlot),
//! `/session.json` ([`Session`]), `/replay.json` (a replay's frames) and `/ws` (live frames,
//! [`SEND_HZ`] per vehicle). At most [`MAX_VIEWERS`] WebSockets at once; more are answered
//! 503. A viewer that sends anything but [`Inbound`] is closed; one that stops reading is
//! sent nothing more (each tick sends the latest state) and dropped after [`SEND_TIMEOUT`].

use std::net::{SocketAddr, TcpListener};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use axum::Router;
use axum::extract::State;
use axum::extract::ws::{CloseFrame, Message, Utf8Bytes, WebSocket, WebSocketUpgrade, close_code};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::serve::ListenerExt;
use tokio::sync::Semaphore;

use super::assets::ASSETS;
use super::schema::{Frame, Inbound, MAX_INBOUND_BYTES, Session};
use super::state::VehicleFeed;

/// Frames per second per vehicle on the WebSocket.
pub const SEND_HZ: f64 = 50.0;
/// WebSockets served at once.
pub const MAX_VIEWERS: usize = 32;
/// How long one message may take to leave before the viewer is dropped.
pub const SEND_TIMEOUT: Duration = Duration::from_secs(5);

/// What a server shows.
pub enum Content {
    /// Running vehicles' slots.
    Live(Vec<Arc<VehicleFeed>>),
    /// A recorded run: its frames as JSON (an array of frames).
    Replay(String),
}

/// Counters, for the tests and the benchmark.
#[derive(Debug, Default)]
pub struct ServerStats {
    /// WebSocket frames sent.
    pub frames_sent: AtomicU64,
    /// Viewers refused for [`MAX_VIEWERS`].
    pub refused: AtomicU64,
    /// Viewers closed for what they sent.
    pub closed_bad_input: AtomicU64,
    /// Viewers dropped for not reading.
    pub dropped_stalled: AtomicU64,
}

struct App {
    /// What `/session.json` says (live: each vehicle's plan as it is at the request).
    session: Session,
    content: Content,
    /// Each live vehicle's last frame and its JSON: serialised once for every viewer.
    encoded: Vec<Mutex<Option<(Frame, Utf8Bytes)>>>,
    viewers: Arc<Semaphore>,
    stats: Arc<ServerStats>,
    stop: Arc<AtomicBool>,
}

/// A running server.
pub struct ViewServer {
    /// Where it listens.
    pub addr: SocketAddr,
    /// Its counters.
    pub stats: Arc<ServerStats>,
    thread: JoinHandle<()>,
}

impl ViewServer {
    /// Waits for the thread to end (after `stop` is set).
    pub fn join(self) {
        let _ = self.thread.join();
    }
}

/// Binds `addr` now (so a taken port is an error here) and serves on a thread until `stop`.
pub fn spawn(
    addr: SocketAddr,
    session: &Session,
    content: Content,
    stop: Arc<AtomicBool>,
) -> std::io::Result<ViewServer> {
    let listener = TcpListener::bind(addr)?;
    listener.set_nonblocking(true)?;
    let addr = listener.local_addr()?;
    let stats = Arc::new(ServerStats::default());
    let vehicles = match &content {
        Content::Live(feeds) => feeds.len(),
        Content::Replay(_) => 0,
    };
    let app = Arc::new(App {
        session: session.clone(),
        encoded: (0..vehicles).map(|_| Mutex::new(None)).collect(),
        content,
        viewers: Arc::new(Semaphore::new(MAX_VIEWERS)),
        stats: stats.clone(),
        stop,
    });
    let thread = std::thread::Builder::new()
        .name("view".into())
        .spawn(move || run(listener, app))?;
    Ok(ViewServer {
        addr,
        stats,
        thread,
    })
}

fn run(listener: TcpListener, app: Arc<App>) {
    let runtime = match tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
    {
        Ok(r) => r,
        Err(e) => return tracing::error!("view server: no runtime: {e}"),
    };
    let stop = app.stop.clone();
    runtime.block_on(async move {
        let listener = match tokio::net::TcpListener::from_std(listener) {
            Ok(l) => l,
            Err(e) => return tracing::error!("view server: {e}"),
        };
        // A small send buffer per connection: what a stalled viewer holds in the kernel is
        // bounded, and its sends block (and time out) soon.
        let listener = listener.tap_io(|tcp| set_send_buffer(tcp, SEND_BUFFER_BYTES));
        let serve = axum::serve(listener, router(app));
        tokio::select! {
            r = serve => if let Err(e) = r { tracing::error!("view server: {e}") },
            _ = stopped(&stop) => {}
        }
    });
    // Dropping the runtime ends every viewer's task.
}

/// Kernel send buffer of each connection, bytes.
const SEND_BUFFER_BYTES: libc::c_int = 256 * 1024;

fn set_send_buffer(tcp: &tokio::net::TcpStream, bytes: libc::c_int) {
    use std::os::fd::AsRawFd;
    // SAFETY: setsockopt on a socket we own, with a c_int option value of its size.
    let r = unsafe {
        libc::setsockopt(
            tcp.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_SNDBUF,
            (&bytes as *const libc::c_int).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
    if r != 0 {
        tracing::debug!("view: SO_SNDBUF: {}", std::io::Error::last_os_error());
    }
}

async fn stopped(stop: &AtomicBool) {
    while !stop.load(Ordering::Relaxed) {
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

fn router(app: Arc<App>) -> Router {
    let mut router = Router::new();
    for asset in ASSETS {
        router = router.route(
            asset.path,
            get(move || async move {
                (
                    [
                        (header::CONTENT_TYPE, asset.content_type),
                        (header::CACHE_CONTROL, "no-cache"),
                    ],
                    asset.body,
                )
            }),
        );
    }
    router
        .route("/session.json", get(session))
        .route("/replay.json", get(replay))
        .route("/ws", get(websocket))
        .with_state(app)
}

fn json(body: String) -> Response {
    ([(header::CONTENT_TYPE, "application/json")], body).into_response()
}

async fn session(State(app): State<Arc<App>>) -> Response {
    let session = match &app.content {
        Content::Live(feeds) => Session {
            vehicles: feeds.iter().map(|f| f.info_now()).collect(),
            ..app.session.clone()
        },
        Content::Replay(_) => app.session.clone(),
    };
    match serde_json::to_string(&session) {
        Ok(body) => json(body),
        Err(e) => (StatusCode::INTERNAL_SERVER_ERROR, format!("{e}\n")).into_response(),
    }
}

async fn replay(State(app): State<Arc<App>>) -> Response {
    match &app.content {
        Content::Replay(frames) => json(frames.clone()),
        Content::Live(_) => {
            (StatusCode::NOT_FOUND, "live: the frames come on /ws\n").into_response()
        }
    }
}

async fn websocket(State(app): State<Arc<App>>, ws: WebSocketUpgrade) -> Response {
    let Ok(permit) = app.viewers.clone().try_acquire_owned() else {
        app.stats.refused.fetch_add(1, Ordering::Relaxed);
        return (
            StatusCode::SERVICE_UNAVAILABLE,
            format!("{MAX_VIEWERS} viewers already: close one\n"),
        )
            .into_response();
    };
    ws.max_message_size(MAX_INBOUND_BYTES)
        .max_frame_size(MAX_INBOUND_BYTES)
        .on_upgrade(move |socket| async move {
            viewer(socket, &app).await;
            drop(permit);
        })
}

/// One viewer: the latest frame of every vehicle each tick; what it sends is checked.
async fn viewer(mut socket: WebSocket, app: &App) {
    let Content::Live(feeds) = &app.content else {
        return close(socket, close_code::POLICY, "a replay: fetch /replay.json").await;
    };
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / SEND_HZ));
    // A late tick is skipped, not caught up: the viewer gets the latest, never a backlog.
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    loop {
        tokio::select! {
            _ = tick.tick() => {
                if app.stop.load(Ordering::Relaxed) {
                    return close(socket, close_code::AWAY, "the simulator stops").await;
                }
                for (feed, encoded) in feeds.iter().zip(&app.encoded) {
                    let Some(text) = encode(feed, encoded) else { continue };
                    match tokio::time::timeout(SEND_TIMEOUT, socket.send(Message::Text(text))).await {
                        Ok(Ok(())) => app.stats.frames_sent.fetch_add(1, Ordering::Relaxed),
                        Ok(Err(_)) => return,
                        Err(_) => {
                            app.stats.dropped_stalled.fetch_add(1, Ordering::Relaxed);
                            tracing::info!("view: a viewer stopped reading; dropped");
                            return;
                        }
                    };
                }
            }
            message = socket.recv() => match message {
                None | Some(Err(_)) | Some(Ok(Message::Close(_))) => return,
                Some(Ok(Message::Ping(_) | Message::Pong(_))) => {}
                Some(Ok(Message::Text(text))) if serde_json::from_str::<Inbound>(&text).is_ok() => {}
                Some(Ok(_)) => {
                    app.stats.closed_bad_input.fetch_add(1, Ordering::Relaxed);
                    return close(socket, close_code::POLICY, "expected {\"type\":\"ping\"}").await;
                }
            },
        }
    }
}

/// The JSON of `feed`'s latest frame, from `encoded` when no other viewer has changed it.
fn encode(feed: &VehicleFeed, encoded: &Mutex<Option<(Frame, Utf8Bytes)>>) -> Option<Utf8Bytes> {
    let frame = feed.frame()?;
    let mut cached = encoded.lock().unwrap_or_else(|e| e.into_inner());
    if let Some((f, text)) = cached.as_ref()
        && *f == frame
    {
        return Some(text.clone());
    }
    let text = Utf8Bytes::from(serde_json::to_string(&frame).ok()?);
    *cached = Some((frame, text.clone()));
    Some(text)
}

async fn close(mut socket: WebSocket, code: u16, reason: &'static str) {
    let frame = CloseFrame {
        code,
        reason: reason.into(),
    };
    let _ = tokio::time::timeout(
        Duration::from_secs(1),
        socket.send(Message::Close(Some(frame))),
    )
    .await;
}
