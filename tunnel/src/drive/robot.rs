//! The robot's side: a Zenoh queryable on each robot's two keys, whose requests are checked
//! on Zenoh's thread (the key, the bytes, an e-stop on the e-stop key, the age, the rate) and
//! handed to one worker thread, which passes them to the daemon's command service as an
//! ordinary iceoryx2 client and relays the daemon's answer. Who may send on which key is the
//! Zenoh access control's ([`crate::policy::robot_access_control`]): a query from a
//! certificate that may not drive never reaches this code.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicU8, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use iceoryx2::pending_response::PendingResponse;
use iceoryx2::port::client::RequestSendError;
use ipc_types::services::{open_command_client, CommandClient, CommandFactory};
use ipc_types::{CommandKind, CommandRequest, CommandResponse, IpcError, ServiceNames, Svc};
use zenoh::query::{Query, Queryable};
use zenoh::{Session, Wait};

use super::{
    Answer, Budget, Channel, Clock, Counters, Counts, DriveError, Freshness, Log, Origin, Report,
    Request, BUDGET, BUDGET_PERIOD, MAX_AGE,
};

/// Requests waiting between Zenoh's threads and the worker; more are answered "busy".
const QUEUE: usize = 32;
/// Requests waiting for a free slot to one daemon, per key.
const WAITING: usize = 8;
/// How long the daemon has to answer one request (it serves every 10 ms).
const DAEMON_TIMEOUT: Duration = Duration::from_millis(500);
/// The worker's round while requests are with the daemon.
const POLL: Duration = Duration::from_micros(500);
/// Its wait for work while nothing is.
const IDLE: Duration = Duration::from_millis(100);

/// One checked request on its way to the daemon.
struct Incoming {
    robot: usize,
    channel: Channel,
    request: Request,
    query: Query,
    /// When it arrived here, and how late it already was then.
    arrived: Instant,
    late: Duration,
}

/// What Zenoh's threads and the worker share.
struct Shared {
    counters: Counters,
    freshness: Mutex<Freshness>,
    /// Per robot: the command key's budget, the e-stop key's.
    budgets: Vec<Mutex<[Budget; 2]>>,
    /// Per robot: the mode of the daemon's last answer, for the tunnel's own refusals.
    modes: Vec<AtomicU8>,
    clock: Clock,
}

impl Shared {
    fn refuse(&self, robot: usize, query: &Query, counter: &AtomicU64, why: &str) {
        Counters::add(counter);
        let mode = self.modes[robot].load(Ordering::Relaxed);
        reply(query, &Answer::refusal(mode, why));
    }
}

/// Answers `query`. Zenoh sends a reply with its query's priority and congestion control
/// (the viewer's: [`Channel::priority`], dropped rather than waited for on a full link).
fn reply(query: &Query, answer: &Answer) {
    // A viewer that went away takes no answer; nothing to do about it.
    let _ = query
        .reply(query.key_expr().clone(), answer.encode())
        .wait();
}

/// The robot's command path, running until [`Robot::stop`].
pub struct Robot {
    _queryables: Vec<Queryable<()>>,
    shared: Arc<Shared>,
    stop: Arc<AtomicBool>,
    worker: Option<JoinHandle<()>>,
}

impl Robot {
    /// Declares both keys of every robot in `robots` on `session` and starts the worker.
    pub fn start(session: &Session, robots: &[ServiceNames], log: Log) -> Result<Self, DriveError> {
        let shared = Arc::new(Shared {
            counters: Counters::default(),
            freshness: Mutex::new(Freshness::default()),
            budgets: robots
                .iter()
                .map(|_| {
                    Mutex::new([
                        Budget::new(BUDGET_PERIOD, BUDGET),
                        Budget::new(BUDGET_PERIOD, BUDGET),
                    ])
                })
                .collect(),
            modes: robots.iter().map(|_| AtomicU8::new(0)).collect(),
            clock: Clock::default(),
        });
        let (tx, rx) = sync_channel::<Incoming>(QUEUE);
        let mut queryables = Vec::new();
        for (robot, names) in robots.iter().enumerate() {
            for channel in [Channel::Command, Channel::EStop] {
                let key = channel.key(names);
                let on_query = {
                    let shared = Arc::clone(&shared);
                    let tx = tx.clone();
                    let key = key.clone();
                    move |query: Query| admit(&shared, &tx, robot, channel, &key, query)
                };
                let queryable = session
                    .declare_queryable(&key)
                    .callback(on_query)
                    .wait()
                    .map_err(|e| DriveError::Declare {
                        key: key.clone(),
                        detail: e.to_string(),
                    })?;
                queryables.push(queryable);
            }
        }
        let node = ipc_types::services::node("balanced-tunnel-drive")?;
        let stop = Arc::new(AtomicBool::new(false));
        let worker = {
            let shared = Arc::clone(&shared);
            let stop = Arc::clone(&stop);
            let robots = robots.to_vec();
            std::thread::Builder::new()
                .name("drive".into())
                .spawn(move || Worker::new(node, robots, shared, log).run(rx, &stop))
                .map_err(|e| DriveError::Thread(e.to_string()))?
        };
        Ok(Self {
            _queryables: queryables,
            shared,
            stop,
            worker: Some(worker),
        })
    }

    pub fn counts(&self) -> Counts {
        self.shared.counters.snapshot()
    }

    /// Undeclares the keys, answers what is still waiting, and returns the totals.
    pub fn stop(mut self) -> Counts {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(worker) = self.worker.take() {
            let _ = worker.join();
        }
        self.counts()
    }
}

impl Drop for Robot {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// The checks on Zenoh's thread: cheap, never waiting, so that a flood costs the robot an
/// answer per query and nothing more.
fn admit(
    shared: &Shared,
    tx: &SyncSender<Incoming>,
    robot: usize,
    channel: Channel,
    key: &str,
    query: Query,
) {
    let counters = &shared.counters;
    Counters::add(&counters.received);
    // The access control admits queries on exactly this key; one on a wider expression that
    // it let through would be answered by nothing here.
    if query.key_expr().as_str() != key {
        Counters::add(&counters.malformed);
        return;
    }
    let arrived = Instant::now();
    let bytes = query.payload().map(|p| p.to_bytes()).unwrap_or_default();
    let request = match Request::decode(&bytes) {
        Ok(r) => r,
        Err(e) => {
            let why = format!("refused by the robot's tunnel: {e}");
            return shared.refuse(robot, &query, &counters.malformed, &why);
        }
    };
    if channel == Channel::EStop && request.kind != CommandKind::EStop {
        let why = format!(
            "refused by the robot's tunnel: only e-stops are taken on this key, not {}",
            request.kind
        );
        return shared.refuse(robot, &query, &counters.not_estop, &why);
    }
    let late = {
        let mut fresh = shared.freshness.lock().unwrap_or_else(|p| p.into_inner());
        fresh.lateness(request.sender, request.sent_us, shared.clock.us(arrived))
    };
    if late > MAX_AGE {
        let why = stale_reason(late);
        return shared.refuse(robot, &query, &counters.stale, &why);
    }
    let within = {
        let mut budgets = shared.budgets[robot]
            .lock()
            .unwrap_or_else(|p| p.into_inner());
        budgets[channel as usize].take(arrived)
    };
    if !within {
        let why = format!(
            "busy: more than {BUDGET} requests in {} ms on this key, retry",
            BUDGET_PERIOD.as_millis()
        );
        return shared.refuse(robot, &query, &counters.busy, &why);
    }
    let incoming = Incoming {
        robot,
        channel,
        request,
        query,
        arrived,
        late,
    };
    match tx.try_send(incoming) {
        Ok(()) => {}
        Err(TrySendError::Full(i)) => {
            shared.refuse(
                robot,
                &i.query,
                &counters.busy,
                "busy: the robot's tunnel has too many requests waiting, retry",
            );
        }
        Err(TrySendError::Disconnected(i)) => {
            shared.refuse(
                robot,
                &i.query,
                &counters.unanswered,
                "the robot's tunnel is stopping",
            );
        }
    }
}

fn stale_reason(late: Duration) -> String {
    format!(
        "refused by the robot's tunnel: {} ms old (limit {} ms): not replayed",
        late.as_millis(),
        MAX_AGE.as_millis()
    )
}

type Pending = PendingResponse<Svc, CommandRequest, (), CommandResponse, ()>;

/// One robot's key on its way to the daemon: its own client, so that velocity requests holding
/// every slot never hold up an e-stop.
struct Lane {
    client: Option<(CommandFactory, CommandClient)>,
    waiting: VecDeque<Incoming>,
    with_daemon: Vec<(Incoming, Pending, Instant)>,
}

struct Worker {
    node: iceoryx2::node::Node<Svc>,
    robots: Vec<ServiceNames>,
    /// Per robot, the command key's lane and the e-stop key's.
    lanes: Vec<[Lane; 2]>,
    shared: Arc<Shared>,
    log: Log,
    report: Report,
}

impl Worker {
    fn new(
        node: iceoryx2::node::Node<Svc>,
        robots: Vec<ServiceNames>,
        shared: Arc<Shared>,
        log: Log,
    ) -> Self {
        let lane = || Lane {
            client: None,
            waiting: VecDeque::new(),
            with_daemon: Vec::new(),
        };
        Self {
            lanes: robots.iter().map(|_| [lane(), lane()]).collect(),
            node,
            robots,
            shared,
            log,
            report: Report::default(),
        }
    }

    fn run(mut self, rx: Receiver<Incoming>, stop: &AtomicBool) {
        while !stop.load(Ordering::Relaxed) {
            let busy = self
                .lanes
                .iter()
                .flatten()
                .any(|l| !l.with_daemon.is_empty());
            match rx.recv_timeout(if busy { POLL } else { IDLE }) {
                Ok(first) => {
                    self.queue(first);
                    while let Ok(next) = rx.try_recv() {
                        self.queue(next);
                    }
                }
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => break,
            }
            self.send();
            self.collect();
            if let Some(line) = self
                .report
                .due(Instant::now(), self.shared.counters.snapshot())
            {
                (self.log)(line);
            }
        }
        // Whatever is still waiting gets an answer rather than a timeout.
        for lane in self.lanes.iter_mut().flatten() {
            let waiting = lane.waiting.drain(..);
            let with_daemon = lane.with_daemon.drain(..).map(|(i, _, _)| i);
            for i in waiting.chain(with_daemon) {
                self.shared.refuse(
                    i.robot,
                    &i.query,
                    &self.shared.counters.unanswered,
                    "the robot's tunnel is stopping",
                );
            }
        }
    }

    fn queue(&mut self, incoming: Incoming) {
        let lane = &mut self.lanes[incoming.robot][incoming.channel as usize];
        if lane.waiting.len() >= WAITING {
            let why = "busy: every slot to the daemon is taken, retry";
            return self.shared.refuse(
                incoming.robot,
                &incoming.query,
                &self.shared.counters.busy,
                why,
            );
        }
        lane.waiting.push_back(incoming);
    }

    /// Hands every waiting request that is still fresh to its daemon while a slot is free.
    fn send(&mut self) {
        for (robot, names) in self.robots.iter().enumerate() {
            for lane in &mut self.lanes[robot] {
                while let Some(incoming) = lane.waiting.pop_front() {
                    let age = incoming.late + incoming.arrived.elapsed();
                    if age > MAX_AGE {
                        let why = stale_reason(age);
                        self.shared.refuse(
                            robot,
                            &incoming.query,
                            &self.shared.counters.stale,
                            &why,
                        );
                        continue;
                    }
                    if lane.client.is_none() {
                        match open_command_client(&self.node, names) {
                            Ok(opened) => lane.client = Some(opened),
                            Err(e) => {
                                let why = match e {
                                    IpcError::NotRunning { .. } => format!(
                                        "no daemon on the robot: {} does not exist",
                                        names.command()
                                    ),
                                    other => format!("no daemon on the robot: {other}"),
                                };
                                self.shared.refuse(
                                    robot,
                                    &incoming.query,
                                    &self.shared.counters.unanswered,
                                    &why,
                                );
                                continue;
                            }
                        }
                    }
                    let (_, client) = lane.client.as_ref().expect("opened above");
                    match client.send_copy(incoming.request.command()) {
                        Ok(pending) if pending.number_of_server_connections() == 0 => {
                            lane.client = None;
                            let why = format!(
                                "no daemon on the robot: {} has no server",
                                names.command()
                            );
                            self.shared.refuse(
                                robot,
                                &incoming.query,
                                &self.shared.counters.unanswered,
                                &why,
                            );
                        }
                        Ok(pending) => {
                            Counters::add(&self.shared.counters.forwarded);
                            lane.with_daemon.push((incoming, pending, Instant::now()));
                        }
                        Err(RequestSendError::ExceedsMaxActiveRequests) => {
                            lane.waiting.push_front(incoming);
                            break;
                        }
                        Err(e) => {
                            lane.client = None;
                            let why = format!("the daemon's command service: {e:?}");
                            self.shared.refuse(
                                robot,
                                &incoming.query,
                                &self.shared.counters.unanswered,
                                &why,
                            );
                        }
                    }
                }
            }
        }
    }

    /// Relays the daemon's answers; one it does not give in time is a refusal, and the client
    /// is opened afresh for the next request (the daemon may have restarted).
    fn collect(&mut self) {
        for (robot, lanes) in self.lanes.iter_mut().enumerate() {
            for lane in lanes.iter_mut() {
                let mut reopen = false;
                lane.with_daemon.retain(|(incoming, pending, sent)| {
                    let answer = match pending.receive() {
                        Ok(Some(response)) => *response.payload(),
                        Ok(None) if sent.elapsed() < DAEMON_TIMEOUT => return true,
                        outcome => {
                            reopen = true;
                            let why = match outcome {
                                Err(e) => format!("no answer from the daemon: {e:?}"),
                                _ => format!(
                                    "no answer from the daemon within {} ms",
                                    DAEMON_TIMEOUT.as_millis()
                                ),
                            };
                            let c = &self.shared.counters.unanswered;
                            self.shared.refuse(robot, &incoming.query, c, &why);
                            return false;
                        }
                    };
                    let counters = &self.shared.counters;
                    Counters::add(if answer.accepted == 1 {
                        &counters.accepted
                    } else {
                        &counters.refused
                    });
                    self.shared.modes[robot].store(answer.mode, Ordering::Relaxed);
                    reply(
                        &incoming.query,
                        &Answer {
                            response: answer,
                            origin: Origin::Daemon,
                        },
                    );
                    false
                });
                if reopen {
                    lane.client = None;
                }
            }
        }
    }
}
