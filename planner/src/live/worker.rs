//! [`ThreadedPlanner`]: the [`LivePlanner`] with its solves on a worker
//! thread, so the IPC loop keeps taking samples while the search thinks.
//! One solve is out at a time; changes that come meanwhile are solved for
//! by the next one, started when it is finished (no queue to fall behind).

use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender, TryRecvError};
use std::thread::JoinHandle;
use std::time::Duration;

use shared_types::ipc::PlanMsg;

use super::live_planner::{LivePlanner, SolveJob};
use crate::model::Scenario;
use crate::search::Solution;
use crate::search::replan::{ReplanStats, Replanner};

/// Why the worker cannot solve.
#[derive(Debug, thiserror::Error)]
pub enum WorkerError {
    /// The operating system refused to start the worker thread.
    #[error("cannot start the solver thread: {0}")]
    Spawn(#[source] std::io::Error),
    /// The worker thread ended (its solver panicked): no plan will come.
    #[error("the solver thread ended: no more plans")]
    Stopped,
}

/// A solved job, handed back by the worker, with how its replan went.
type Solved = (SolveJob, Solution, Option<ReplanStats>);

/// A live planner whose solves run on a worker thread. Feed samples through
/// [`ThreadedPlanner::live_mut`]; call [`ThreadedPlanner::poll`] after
/// each batch, at [`LivePlanner::poll_timeout`], and when the worker's
/// wake-up ([`ThreadedPlanner::with_waker`]) comes, so that a plan is
/// published as soon as it is solved.
#[derive(Debug)]
pub struct ThreadedPlanner {
    live: LivePlanner,
    jobs: Option<SyncSender<SolveJob>>,
    solved: Receiver<Solved>,
    thread: Option<JoinHandle<()>>,
}

impl ThreadedPlanner {
    /// `live`'s solves on a thread with a [`Replanner`] of its limits (the
    /// deployment's deadline per replan included): incremental replans
    /// from the last plan ([`SolveJob::solve`]).
    ///
    /// ```
    /// use planner::live::{Deployment, LivePlanner, ThreadedPlanner};
    /// use planner::search::Limits;
    /// use std::time::Duration;
    ///
    /// let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/deployment.toml");
    /// let d = Deployment::load(path.as_ref()).unwrap();
    /// let live = LivePlanner::new(d, Limits::default(), 7).unwrap();
    /// let mut p = ThreadedPlanner::new(live).unwrap();
    /// // Nothing heard: nothing solved, nothing out.
    /// assert!(p.poll(Duration::ZERO).unwrap().is_none());
    /// assert!(!p.is_solving());
    /// ```
    pub fn new(live: LivePlanner) -> Result<Self, WorkerError> {
        Self::with_waker(live, || Box::new(|| {}))
    }

    /// As [`ThreadedPlanner::new`], and the worker wakes the caller after
    /// each solve by calling what `make_waker` returns (an IPC loop's event
    /// notifier, so a plan is published as soon as it is solved, not at the
    /// loop's next timeout). `make_waker` runs on the worker thread, since
    /// IPC ports may not cross threads; the wake comes after the result is
    /// ready, so a [`ThreadedPlanner::poll`] it prompts finds it.
    ///
    /// ```
    /// use planner::live::{Deployment, LivePlanner, ThreadedPlanner};
    /// use planner::search::Limits;
    /// use std::sync::mpsc;
    ///
    /// let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/deployment.toml");
    /// let d = Deployment::load(path.as_ref()).unwrap();
    /// let live = LivePlanner::new(d, Limits::default(), 7).unwrap();
    /// let (tx, woken) = mpsc::channel::<()>();
    /// let p = ThreadedPlanner::with_waker(live, move || {
    ///     Box::new(move || tx.send(()).unwrap_or_default())
    /// })
    /// .unwrap();
    /// assert!(!p.is_solving() && woken.try_recv().is_err());
    /// ```
    pub fn with_waker(
        live: LivePlanner,
        make_waker: impl FnOnce() -> Box<dyn FnMut()> + Send + 'static,
    ) -> Result<Self, WorkerError> {
        let mut replanner = Replanner::new(live.limits());
        Self::spawn(
            live,
            move |job| {
                let (sol, stats) = job.solve(&mut replanner);
                (sol, Some(stats))
            },
            make_waker,
        )
    }

    /// `live`'s solves by `solve` on a worker thread (tests give a slow or
    /// blocking one to see the loop go on meanwhile).
    ///
    /// ```
    /// use planner::live::{Deployment, LivePlanner, ThreadedPlanner};
    /// use planner::search::{Limits, Planner};
    /// use std::time::Duration;
    ///
    /// let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/deployment.toml");
    /// let d = Deployment::load(path.as_ref()).unwrap();
    /// let live = LivePlanner::new(d, Limits::default(), 7).unwrap();
    /// // A planner that may search for 50 ms per replan.
    /// let mut planner = Planner::new(Limits {
    ///     time_limit: Some(Duration::from_millis(50)),
    ///     ..live.limits()
    /// });
    /// let mut p = ThreadedPlanner::with_solver(live, move |scn| planner.solve(scn)).unwrap();
    /// // Nothing heard: nothing to wait for.
    /// let none = p.poll_wait(Duration::ZERO, Duration::from_secs(1)).unwrap();
    /// assert!(none.is_none());
    /// ```
    pub fn with_solver(
        live: LivePlanner,
        mut solve: impl FnMut(&Scenario) -> Solution + Send + 'static,
    ) -> Result<Self, WorkerError> {
        Self::spawn(
            live,
            move |job| (solve(job.scenario()), None),
            || Box::new(|| {}),
        )
    }

    fn spawn(
        live: LivePlanner,
        mut solve: impl FnMut(&SolveJob) -> (Solution, Option<ReplanStats>) + Send + 'static,
        make_waker: impl FnOnce() -> Box<dyn FnMut()> + Send + 'static,
    ) -> Result<Self, WorkerError> {
        // Capacity 1 and one job out at a time: a send never waits.
        let (jobs, todo) = mpsc::sync_channel::<SolveJob>(1);
        let (done, solved) = mpsc::sync_channel::<Solved>(1);
        let thread = std::thread::Builder::new()
            .name("planner-solve".into())
            .spawn(move || {
                let mut wake = make_waker();
                while let Ok(job) = todo.recv() {
                    let (sol, stats) = solve(&job);
                    if done.send((job, sol, stats)).is_err() {
                        break; // the planner is gone
                    }
                    wake();
                }
            })
            .map_err(WorkerError::Spawn)?;
        Ok(ThreadedPlanner {
            live,
            jobs: Some(jobs),
            solved,
            thread: Some(thread),
        })
    }

    /// The live planner, to read.
    pub fn live(&self) -> &LivePlanner {
        &self.live
    }

    /// The live planner, to feed samples and times to.
    pub fn live_mut(&mut self) -> &mut LivePlanner {
        &mut self.live
    }

    /// Whether a solve is out on the worker.
    pub fn is_solving(&self) -> bool {
        self.live.is_solving()
    }

    /// The plan of a solve that finished, if one did; then, or when none
    /// is out, starts the solve due at `now`, if any. Never waits.
    pub fn poll(&mut self, now: Duration) -> Result<Option<PlanMsg>, WorkerError> {
        let plan = match self.solved.try_recv() {
            Ok((job, sol, stats)) => self.live.finish_replan(now, job, sol, stats),
            Err(TryRecvError::Empty) => None,
            Err(TryRecvError::Disconnected) => return Err(WorkerError::Stopped),
        };
        self.start(now)?;
        Ok(plan)
    }

    /// As [`ThreadedPlanner::poll`], but waits up to `max` for a solve
    /// out to finish.
    pub fn poll_wait(
        &mut self,
        now: Duration,
        max: Duration,
    ) -> Result<Option<PlanMsg>, WorkerError> {
        if self.is_solving() {
            match self.solved.recv_timeout(max) {
                Ok((job, sol, stats)) => {
                    let plan = self.live.finish_replan(now, job, sol, stats);
                    self.start(now)?;
                    return Ok(plan);
                }
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => return Err(WorkerError::Stopped),
            }
        }
        self.poll(now)
    }

    fn start(&mut self, now: Duration) -> Result<(), WorkerError> {
        if self.is_solving() {
            return Ok(());
        }
        let Some(job) = self.live.start_solve(now) else {
            return Ok(());
        };
        let sent = match &self.jobs {
            Some(j) => j.send(job).is_ok(),
            None => false,
        };
        if sent {
            Ok(())
        } else {
            Err(WorkerError::Stopped)
        }
    }
}

impl Drop for ThreadedPlanner {
    /// Ends the worker: at once when idle; one that is solving is left to
    /// end by itself after that solve, so dropping never waits for a search.
    fn drop(&mut self) {
        self.jobs = None;
        if let Some(t) = self.thread.take()
            && !self.live.is_solving()
        {
            let _ = t.join();
        }
    }
}
