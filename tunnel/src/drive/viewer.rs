//! The viewer's side: this computer's `{prefix}/command` service, served with the daemon's
//! own settings, so that the unchanged `balanced-monitor command …` works here as on the robot;
//! each request becomes one Zenoh query to the robot, and its answer (or the lack of one) the
//! response. Nothing is retried or kept for later: a request the robot does not answer in time
//! is answered "no answer from the robot" and forgotten.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use iceoryx2::active_request::ActiveRequest;
use iceoryx2::port::server::Server;
use ipc_types::services::{create_command_service, CommandFactory};
use ipc_types::{CommandRequest, CommandResponse, ServiceNames, Svc};
use zenoh::handlers::FifoChannelHandler;
use zenoh::qos::CongestionControl;
use zenoh::query::Reply;
use zenoh::sample::Locality;
use zenoh::{Session, Wait};

use super::{Answer, Channel, Clock, Counters, Counts, DriveError, Log, Report, Request, MAX_AGE};

/// Requests on their way to the robot at once, as many as the command service's clients can
/// have waiting (16 clients × 4); more are answered "busy" here.
const IN_FLIGHT: usize = 64;

type CommandServer = Server<Svc, CommandRequest, (), CommandResponse, ()>;
type Active = ActiveRequest<Svc, CommandRequest, (), CommandResponse, ()>;

/// One request with the robot.
struct Forward {
    robot: usize,
    active: Active,
    replies: FifoChannelHandler<Reply>,
    sent: Instant,
}

/// The viewer's command path, running until [`Viewer::stop`].
pub struct Viewer {
    counters: Arc<Counters>,
    stop: Arc<AtomicBool>,
    worker: Option<JoinHandle<()>>,
}

impl Viewer {
    /// Serves the command service of every robot in `robots` on this computer and forwards
    /// its requests over `session`, looking for new ones every `poll`; the robot has `timeout`
    /// to answer each.
    pub fn start(
        session: &Session,
        robots: &[ServiceNames],
        timeout: Duration,
        poll: Duration,
        log: Log,
    ) -> Result<Self, DriveError> {
        let node = ipc_types::services::node("balanced-tunnel-commands")?;
        let mut servers = Vec::new();
        for names in robots {
            let factory = create_command_service(&node, names)?;
            let server = factory
                .server_builder()
                .create()
                .map_err(|e| DriveError::Server {
                    service: names.command(),
                    detail: format!("{e:?}"),
                })?;
            servers.push((factory, server));
        }
        let counters = Arc::new(Counters::default());
        let stop = Arc::new(AtomicBool::new(false));
        let forwarder = Forwarder {
            session: session.clone(),
            robots: robots.to_vec(),
            sender: sender_of(session),
            servers,
            timeout,
            counters: Arc::clone(&counters),
            modes: vec![0; robots.len()],
            clock: Clock::default(),
            seq: 0,
            in_flight: Vec::new(),
            log,
            report: Report::default(),
        };
        let worker = {
            let stop = Arc::clone(&stop);
            std::thread::Builder::new()
                .name("commands".into())
                .spawn(move || {
                    let _node = node;
                    forwarder.run(poll, &stop)
                })
                .map_err(|e| DriveError::Thread(e.to_string()))?
        };
        Ok(Self {
            counters,
            stop,
            worker: Some(worker),
        })
    }

    pub fn counts(&self) -> Counts {
        self.counters.snapshot()
    }

    /// Stops serving, answers what is in flight, and returns the totals.
    pub fn stop(mut self) -> Counts {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(worker) = self.worker.take() {
            let _ = worker.join();
        }
        self.counts()
    }
}

impl Drop for Viewer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// This viewer's sender id on the wire: its Zenoh session's, random for every start.
fn sender_of(session: &Session) -> u64 {
    let zid = session.zid().to_le_bytes();
    u64::from_le_bytes(zid[..8].try_into().expect("a Zenoh id has 16 bytes"))
}

struct Forwarder {
    session: Session,
    robots: Vec<ServiceNames>,
    sender: u64,
    servers: Vec<(CommandFactory, CommandServer)>,
    timeout: Duration,
    counters: Arc<Counters>,
    /// Per robot, the mode of its last answer, for this side's own refusals.
    modes: Vec<u8>,
    clock: Clock,
    seq: u64,
    in_flight: Vec<Forward>,
    log: Log,
    report: Report,
}

impl Forwarder {
    fn run(mut self, poll: Duration, stop: &AtomicBool) {
        let mut last_round = Instant::now();
        while !stop.load(Ordering::Relaxed) {
            let now = Instant::now();
            // Requests that waited while this thread did not run may be that old.
            let gap = now.saturating_duration_since(last_round);
            last_round = now;
            for robot in 0..self.servers.len() {
                while let Ok(Some(active)) = self.servers[robot].1.receive() {
                    self.take(robot, active, gap, now);
                }
            }
            self.collect();
            if let Some(line) = self.report.due(Instant::now(), self.counters.snapshot()) {
                (self.log)(line);
            }
            std::thread::sleep(poll);
        }
        for f in std::mem::take(&mut self.in_flight) {
            let why = "the viewer's tunnel is stopping";
            self.refuse(f.robot, &f.active, &self.counters.unanswered, why);
        }
    }

    fn refuse(&self, robot: usize, active: &Active, counter: &AtomicU64, why: &str) {
        Counters::add(counter);
        respond(active, Answer::refusal(self.modes[robot], why).response);
    }

    /// Why a request was not answered: the link, or a certificate the robot takes no command of
    /// that kind from (its access control drops the query, and the query ends with no reply).
    fn no_answer(&self) -> String {
        format!(
            "no answer from the robot in {} ms: no link, or this certificate may not send it",
            self.timeout.as_millis()
        )
    }

    fn take(&mut self, robot: usize, active: Active, gap: Duration, now: Instant) {
        let c = Arc::clone(&self.counters);
        Counters::add(&c.received);
        if !active.is_connected() {
            // Its client gave up waiting: nobody to answer, and too old to carry out.
            Counters::add(&c.stale);
            return;
        }
        if gap > MAX_AGE {
            let why = format!(
                "refused by the viewer's tunnel: it stalled for {} ms, the request may be as old",
                gap.as_millis()
            );
            return self.refuse(robot, &active, &c.stale, &why);
        }
        if self.in_flight.len() >= IN_FLIGHT {
            let why = format!("busy: {IN_FLIGHT} requests are with the robot already, retry");
            return self.refuse(robot, &active, &c.busy, &why);
        }
        self.seq += 1;
        let request = match Request::of(active.payload(), self.sender, self.clock.us(now), self.seq)
        {
            Ok(r) => r,
            Err(e) => {
                let why = format!("refused by the viewer's tunnel: {e}");
                return self.refuse(robot, &active, &c.malformed, &why);
            }
        };
        let channel = Channel::of(request.kind);
        let key = channel.key(&self.robots[robot]);
        // Dropped rather than waited for when the link is full: this thread never blocks, and
        // the request is answered "no answer" after the timeout.
        let sent = self
            .session
            .get(&key)
            .payload(request.encode().to_vec())
            .priority(channel.priority())
            .congestion_control(CongestionControl::Drop)
            .timeout(self.timeout)
            .allowed_destination(Locality::Remote)
            .wait();
        match sent {
            Ok(replies) => {
                Counters::add(&c.forwarded);
                self.in_flight.push(Forward {
                    robot,
                    active,
                    replies,
                    sent: now,
                });
            }
            Err(e) => {
                let why = format!("cannot send to the robot: {e}");
                self.refuse(robot, &active, &c.unanswered, &why);
            }
        }
    }

    /// Answers every request whose reply arrived, or whose query ended without one.
    fn collect(&mut self) {
        let in_flight = std::mem::take(&mut self.in_flight);
        for f in in_flight {
            let reply = match f.replies.try_recv() {
                Ok(Some(reply)) => reply,
                Ok(None) if f.sent.elapsed() <= self.timeout + Duration::from_millis(100) => {
                    self.in_flight.push(f);
                    continue;
                }
                _ => {
                    let why = self.no_answer();
                    self.refuse(f.robot, &f.active, &self.counters.unanswered, &why);
                    continue;
                }
            };
            match reply.result() {
                Ok(sample) => match Answer::decode(&sample.payload().to_bytes()) {
                    Ok(answer) => {
                        let c = &self.counters;
                        Counters::add(if answer.response.accepted == 1 {
                            &c.accepted
                        } else {
                            &c.refused
                        });
                        self.modes[f.robot] = answer.response.mode;
                        respond(&f.active, answer.response);
                    }
                    Err(e) => {
                        let why = format!("the robot's answer: {e}");
                        self.refuse(f.robot, &f.active, &self.counters.malformed, &why);
                    }
                },
                // The robot never answers with an error: this is Zenoh's own, a timeout.
                Err(e) => {
                    let text = e.payload().try_to_string().unwrap_or_default().to_string();
                    let why = if text == "Timeout" {
                        self.no_answer()
                    } else {
                        format!("no answer from the robot: {text}")
                    };
                    self.refuse(f.robot, &f.active, &self.counters.unanswered, &why);
                }
            }
        }
    }
}

fn respond(active: &Active, response: CommandResponse) {
    // A client that went away takes no answer.
    let _ = active.send_copy(response);
}
