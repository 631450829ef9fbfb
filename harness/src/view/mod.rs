//! The live view (`harness run --view`, `harness view RUN_DIR`): a page served by the harness
//! itself (`page.html`, everything inline: no resource from the internet) that shows the swarm
//! over the flow field and the cells, robots coloured by mode, RMSE and the populations per
//! cell over time, the tick rate and the faults as they happen.
//!
//! A live run's frames come from the world's recording as it is written
//! (`record/world.rec`, `cellbus::trace`: its state every record period, its notes), which
//! `follow` reads as it grows, in both modes. A finished run's come from its `run.mcap` or,
//! without one, from `population.csv` and `snapshots.csv` (`load`), and `play` releases them at
//! a pace. The server answers three requests: `/` (the page), `/meta` (the run: bounds, cells,
//! desired counts, modes) and `/updates?since=F&notes=K` (the frames from F on, the latest
//! one's positions and flow field, the notes from K on, whether the run ended).

mod load;

use std::io::{BufRead, BufReader, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use cellbus::Mode;
use cellbus::trace::{Reader, Record, WorldEntry};
use serde::Serialize;

pub use load::load;

/// The default address of `--view`.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8080";

const PAGE: &str = include_str!("page.html");

/// One moment of the run as the page shows it.
#[derive(Debug, Clone, Serialize)]
pub struct Frame {
    pub tick: u64,
    pub t: f64,
    pub rmse: f64,
    pub population: Vec<u32>,
    pub outside: u32,
    pub quarantined: u32,
    /// Wall seconds since the view started, when the frame came.
    pub wall_s: f64,
    #[serde(skip)]
    pub x: Vec<f64>,
    #[serde(skip)]
    pub y: Vec<f64>,
    /// Per robot: its mode's index in `Meta::modes`.
    #[serde(skip)]
    pub mode: Vec<u8>,
}

/// A fault or a lost robot, as it happened.
#[derive(Debug, Clone, Serialize)]
pub struct Note {
    pub tick: u64,
    pub level: u8,
    pub text: String,
}

/// What the page is told of the run once.
#[derive(Debug, Clone, Serialize)]
pub struct Meta {
    pub scenario: String,
    pub robots: u32,
    pub bounds: [f64; 4],
    /// Each cell's rectangle `[x0, y0, x1, y1]`.
    pub cells: Vec<[f64; 4]>,
    pub desired: Vec<u32>,
    pub control_dt: f64,
    pub t_end: f64,
    /// Mode names, by index; the last two are `none` (no command taken) and `quarantined`.
    pub modes: Vec<&'static str>,
    /// A live run, or a finished one played back.
    pub live: bool,
}

/// The index of a mode in `Meta::modes`.
pub fn mode_index(mode: Option<Mode>, quarantined: bool) -> u8 {
    match (quarantined, mode) {
        (true, _) => Mode::ALL.len() as u8 + 1,
        (false, None) => Mode::ALL.len() as u8,
        (false, Some(m)) => Mode::ALL.iter().position(|&x| x == m).unwrap_or(0) as u8,
    }
}

fn mode_names() -> Vec<&'static str> {
    Mode::ALL.iter().map(|m| m.name()).chain(["none", "quarantined"]).collect()
}

#[derive(Debug, Default)]
struct Shared {
    frames: Vec<Frame>,
    notes: Vec<Note>,
    ended: bool,
}

/// A running view: its server and what it shows.
pub struct View {
    pub url: String,
    shared: Arc<Mutex<Shared>>,
    stop: Arc<AtomicBool>,
    server: Option<JoinHandle<()>>,
    feeder: Option<JoinHandle<()>>,
    started: Instant,
}

impl std::fmt::Debug for View {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("View").field("url", &self.url).finish_non_exhaustive()
    }
}

/// `--view`'s address: `HOST:PORT` (port 0: any free one).
pub fn parse_addr(text: &str) -> Result<SocketAddr, String> {
    text.parse().map_err(|_| format!("`{text}` is no address: give HOST:PORT, e.g. 127.0.0.1:8080 (port 0: any free port)"))
}

/// What the page needs of `scenario` (with its flow, for the field drawn behind the swarm).
pub fn meta(scenario: &scenario::Scenario, live: bool) -> anyhow::Result<(Meta, Box<dyn world::Flow>)> {
    let map = scenario.cell_map()?;
    let desired = scenario.desired_counts(&map)?.to_vec();
    let b = map.bounds();
    let cells = map
        .cells()
        .iter()
        .map(|c| {
            let cellmap::Shape::Rect(r) = c.shape;
            [r.x0, r.y0, r.x1, r.y1]
        })
        .collect();
    let flow = scenario.build_flow()?;
    let meta = Meta {
        scenario: scenario.name.clone(),
        robots: scenario.robots,
        bounds: [b.x0, b.y0, b.x1, b.y1],
        cells,
        desired,
        control_dt: scenario.physics.control_dt(),
        t_end: scenario.t_end,
        modes: mode_names(),
        live,
    };
    Ok((meta, flow))
}

impl View {
    /// Serve the page at `addr`.
    pub fn start(addr: SocketAddr, meta: Meta, flow: Box<dyn world::Flow>) -> anyhow::Result<View> {
        let listener = TcpListener::bind(addr).with_context(|| {
            format!("cannot serve the view at {addr}: the port is taken or not allowed; give another with --view=HOST:PORT (port 0: any free port)")
        })?;
        let local = listener.local_addr()?;
        listener.set_nonblocking(true)?;
        let shared = Arc::new(Mutex::new(Shared::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let server = {
            let (shared, stop) = (Arc::clone(&shared), Arc::clone(&stop));
            let meta = serde_json::to_string(&meta)?;
            std::thread::Builder::new().name("view".into()).spawn(move || serve(&listener, &meta, &*flow, &shared, &stop))?
        };
        Ok(View { url: format!("http://{local}/"), shared, stop, server: Some(server), feeder: None, started: Instant::now() })
    }

    /// Show the world's recording at `path` as it is written, until `finish`.
    pub fn follow(&mut self, path: PathBuf) -> anyhow::Result<()> {
        let (shared, stop, started) = (Arc::clone(&self.shared), Arc::clone(&self.stop), self.started);
        self.feeder = Some(std::thread::Builder::new().name("view-follow".into()).spawn(move || follow(&path, &shared, &stop, started))?);
        Ok(())
    }

    /// Show `frames` and `notes` of a finished run, `pace` simulated time units per wall
    /// second.
    pub fn play(&mut self, frames: Vec<Frame>, notes: Vec<Note>, pace: f64) -> anyhow::Result<()> {
        let (shared, stop, started) = (Arc::clone(&self.shared), Arc::clone(&self.stop), self.started);
        self.feeder =
            Some(std::thread::Builder::new().name("view-play".into()).spawn(move || play(frames, notes, pace, &shared, &stop, started))?);
        Ok(())
    }

    /// The run is over: the page is told, given `grace` to fetch the last frames, and the
    /// server ends.
    pub fn finish(mut self, grace: Duration) {
        // The follower reads what is left of the file first.
        if let Some(f) = self.feeder.take() {
            self.shared.lock().map(|mut s| s.ended = true).ok();
            let _ = f.join();
        }
        self.shared.lock().map(|mut s| s.ended = true).ok();
        std::thread::sleep(grace);
        self.stop.store(true, Ordering::Relaxed);
        if let Some(s) = self.server.take() {
            let _ = s.join();
        }
    }

    /// Serve until `stop` is set (a signal), then end.
    pub fn wait(mut self, until: &AtomicBool) {
        while !until.load(Ordering::Relaxed) {
            std::thread::sleep(Duration::from_millis(50));
        }
        self.stop.store(true, Ordering::Relaxed);
        for t in [self.feeder.take(), self.server.take()].into_iter().flatten() {
            let _ = t.join();
        }
    }
}

impl Drop for View {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// Read the world's recording at `path` as it grows: each whole state a frame, each note a
/// note; once the run `ended`, what is left, then stop.
fn follow(path: &Path, shared: &Mutex<Shared>, stop: &AtomicBool, started: Instant) {
    use std::io::Read;
    let mut file: Option<std::fs::File> = None;
    // Bytes read and not yet decoded: a record cut by the end of what is written so far.
    let mut buf = Vec::new();
    let mut magic = false;
    loop {
        let ended = shared.lock().map(|s| s.ended).unwrap_or(true);
        if file.is_none() {
            file = std::fs::File::open(path).ok();
        }
        if let Some(f) = file.as_mut() {
            let _ = f.read_to_end(&mut buf);
            if !magic && buf.len() >= cellbus::trace::MAGIC.len() {
                if buf[..cellbus::trace::MAGIC.len()] != cellbus::trace::MAGIC {
                    tracing::warn!(path = %path.display(), "the world's recording is of another version: the view shows nothing");
                    return;
                }
                buf.drain(..cellbus::trace::MAGIC.len());
                magic = true;
            }
            if magic {
                let mut reader = Reader::after_magic(std::io::Cursor::new(&buf[..]));
                let mut consumed = 0;
                let mut records = Vec::new();
                let mut reader_failed = false;
                loop {
                    match reader.next_record() {
                        Ok(Some(record)) => {
                            consumed = reader.get_ref().position() as usize;
                            records.push(record);
                        }
                        Ok(None) => break,
                        Err(_) => {
                            reader_failed = true;
                            break;
                        }
                    }
                }
                buf.drain(..consumed);
                let wall_s = started.elapsed().as_secs_f64();
                let Ok(mut s) = shared.lock() else { return };
                for record in records {
                    match record {
                        Record::World(WorldEntry::State(w)) => push(
                            &mut s.frames,
                            Frame {
                                tick: w.tick,
                                t: w.t,
                                rmse: w.rmse,
                                quarantined: w.robots.iter().filter(|r| r.2).count() as u32,
                                population: w.population,
                                outside: w.outside,
                                wall_s,
                                x: w.robots.iter().map(|r| r.0[0]).collect(),
                                y: w.robots.iter().map(|r| r.0[1]).collect(),
                                mode: w.robots.iter().map(|r| mode_index(r.1, r.2)).collect(),
                            },
                        ),
                        Record::World(WorldEntry::Note { tick, level, text }) => s.notes.push(Note { tick, level, text }),
                        _ => {}
                    }
                }
                if reader_failed {
                    tracing::warn!(path = %path.display(), "the world's recording holds a record this build cannot read: the view stops following it");
                    return;
                }
            }
        }
        if ended || stop.load(Ordering::Relaxed) {
            return;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Add `frame`; only the latest frame keeps its robots' positions (the page draws those).
fn push(frames: &mut Vec<Frame>, frame: Frame) {
    if let Some(last) = frames.last_mut() {
        last.x = Vec::new();
        last.y = Vec::new();
        last.mode = Vec::new();
    }
    frames.push(frame);
}

fn play(frames: Vec<Frame>, notes: Vec<Note>, pace: f64, shared: &Mutex<Shared>, stop: &AtomicBool, started: Instant) {
    let t0 = frames.first().map_or(0.0, |f| f.t);
    let begun = Instant::now();
    let mut notes = notes.into_iter().peekable();
    for mut f in frames {
        let due = Duration::try_from_secs_f64(((f.t - t0) / pace).max(0.0)).unwrap_or(Duration::MAX);
        while begun.elapsed() < due {
            if stop.load(Ordering::Relaxed) {
                return;
            }
            std::thread::sleep((due - begun.elapsed()).min(Duration::from_millis(20)));
        }
        f.wall_s = started.elapsed().as_secs_f64();
        let Ok(mut s) = shared.lock() else { return };
        while let Some(n) = notes.next_if(|n| n.tick <= f.tick) {
            s.notes.push(n);
        }
        push(&mut s.frames, f);
    }
    if let Ok(mut s) = shared.lock() {
        s.notes.extend(notes);
        s.ended = true;
    }
}

/// The velocity field at time `t` on a coarse grid over `bounds`.
#[derive(Serialize)]
struct Field {
    nx: usize,
    ny: usize,
    u: Vec<f32>,
    v: Vec<f32>,
}

fn field(flow: &dyn world::Flow, b: cellmap::Rect, t: f64) -> Field {
    let (nx, ny) = (24, 24);
    let (mut u, mut v) = (Vec::with_capacity(nx * ny), Vec::with_capacity(nx * ny));
    for j in 0..ny {
        for i in 0..nx {
            let p = cellmap::Point::new(
                b.x0 + (i as f64 + 0.5) / nx as f64 * (b.x1 - b.x0),
                b.y0 + (j as f64 + 0.5) / ny as f64 * (b.y1 - b.y0),
            );
            let w = flow.velocity(p, t);
            u.push(w.x as f32);
            v.push(w.y as f32);
        }
    }
    Field { nx, ny, u, v }
}

#[derive(Serialize)]
struct Latest<'a> {
    tick: u64,
    t: f64,
    x: &'a [f64],
    y: &'a [f64],
    mode: &'a [u8],
    field: Field,
}

#[derive(Serialize)]
struct Updates<'a> {
    next: usize,
    frames: &'a [Frame],
    latest: Option<Latest<'a>>,
    notes_next: usize,
    notes: &'a [Note],
    ended: bool,
}

/// Connections answered at once, at most (a browser opens a few).
const CONNECTIONS: usize = 16;

fn serve(listener: &TcpListener, meta: &str, flow: &(dyn world::Flow + 'static), shared: &Arc<Mutex<Shared>>, stop: &AtomicBool) {
    let bounds = flow.bounds();
    let open = std::sync::atomic::AtomicUsize::new(0);
    let flow: &(dyn world::Flow + 'static) = flow;
    std::thread::scope(|scope| {
        while !stop.load(Ordering::Relaxed) {
            match listener.accept() {
                // Each on a thread of its own, so a slow client holds up no other.
                Ok((stream, _)) if open.load(Ordering::Relaxed) < CONNECTIONS => {
                    open.fetch_add(1, Ordering::Relaxed);
                    let open = &open;
                    scope.spawn(move || {
                        if let Err(e) = answer(stream, meta, flow, bounds, shared) {
                            tracing::debug!(error = %e, "a view request failed");
                        }
                        open.fetch_sub(1, Ordering::Relaxed);
                    });
                }
                Ok(_) => {}
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => std::thread::sleep(Duration::from_millis(10)),
                Err(e) => {
                    tracing::warn!(error = %e, "the view cannot take connections");
                    std::thread::sleep(Duration::from_millis(100));
                }
            }
        }
    });
}

/// The most a request may be: its line and headers.
const REQUEST_BYTES: u64 = 16 << 10;
/// The longest a request may take to arrive.
const REQUEST_TIME: Duration = Duration::from_secs(3);

/// The value of `key` in a query string.
fn query(q: &str, key: &str) -> Option<usize> {
    q.split('&').find_map(|kv| kv.strip_prefix(key).and_then(|v| v.strip_prefix('='))).and_then(|v| v.parse().ok())
}

fn answer(stream: TcpStream, meta: &str, flow: &dyn world::Flow, bounds: cellmap::Rect, shared: &Mutex<Shared>) -> anyhow::Result<()> {
    use std::io::Read;
    stream.set_nonblocking(false)?;
    stream.set_read_timeout(Some(Duration::from_millis(500)))?;
    stream.set_write_timeout(Some(Duration::from_secs(5)))?;
    let arrived_by = Instant::now() + REQUEST_TIME;
    let mut reader = BufReader::new(stream.try_clone()?.take(REQUEST_BYTES));
    let mut line = String::new();
    reader.read_line(&mut line)?;
    // The headers: read and ignored.
    loop {
        if Instant::now() > arrived_by {
            bail!("a request took longer than {} s to arrive", REQUEST_TIME.as_secs());
        }
        let mut h = String::new();
        if reader.read_line(&mut h)? == 0 || h == "\r\n" || h == "\n" {
            break;
        }
    }
    let mut parts = line.split_whitespace();
    let (method, target) = (parts.next().unwrap_or(""), parts.next().unwrap_or("/"));
    let (path, q) = target.split_once('?').unwrap_or((target, ""));
    let (status, kind, body) = match (method, path) {
        ("GET", "/" | "/index.html") => ("200 OK", "text/html; charset=utf-8", PAGE.to_string()),
        ("GET", "/meta") => ("200 OK", "application/json", meta.to_string()),
        ("GET", "/updates") => {
            let since = query(q, "since").unwrap_or(0);
            let notes_since = query(q, "notes").unwrap_or(0);
            let Ok(s) = shared.lock() else { bail!("the view's state is poisoned") };
            let frames = &s.frames[since.min(s.frames.len())..];
            let latest = s.frames.last().filter(|_| !frames.is_empty() || since == 0).map(|f| Latest {
                tick: f.tick,
                t: f.t,
                x: &f.x,
                y: &f.y,
                mode: &f.mode,
                field: field(flow, bounds, f.t),
            });
            let updates = Updates {
                next: s.frames.len(),
                frames,
                latest,
                notes_next: s.notes.len(),
                notes: &s.notes[notes_since.min(s.notes.len())..],
                ended: s.ended,
            };
            ("200 OK", "application/json", serde_json::to_string(&updates)?)
        }
        ("GET", _) => ("404 Not Found", "text/plain", "not found\n".to_string()),
        _ => ("405 Method Not Allowed", "text/plain", "only GET\n".to_string()),
    };
    let mut stream = stream;
    write!(
        stream,
        "HTTP/1.1 {status}\r\nContent-Type: {kind}\r\nContent-Length: {}\r\nCache-Control: no-store\r\nConnection: close\r\n\r\n",
        body.len()
    )?;
    stream.write_all(body.as_bytes())?;
    stream.flush()?;
    Ok(())
}
