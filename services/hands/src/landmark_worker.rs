//! A persistent thread running a second session of the hand landmark model, so a frame's second
//! hand ROI is inferred while the caller runs the first (`landmark_workers = 2`). The caller
//! crops and decodes; only the model run (~6.6 ms of the ~7 ms per ROI) moves to the worker. The
//! crop travels over a channel and comes back with the outputs, so no buffer is allocated per
//! frame. At most one job is in flight: [`LandmarkWorker::submit`], then the caller runs its own
//! ROI, then [`LandmarkWorker::take_back`]: a job the worker has not started yet (its thread was
//! not scheduled: every core busy) comes back and the caller runs it itself, so a frame never
//! waits on a thread that has not run; otherwise [`LandmarkWorker::collect`] waits for it.

use std::sync::mpsc::{self, Receiver, Sender};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;

use mimic_vision::stage::{ModelError, ModelRunError};

use crate::estimator::{HandsError, ModelRunner};

/// The worker's answer: the input buffer back, and the model's outputs or its error.
struct Done {
    input: Vec<f32>,
    output: Result<Vec<Vec<f32>>, ModelRunError>,
}

/// The job's input until the worker or the caller (taking it back) takes it.
type Slot = Arc<Mutex<Option<Vec<f32>>>>;

fn lock(slot: &Slot) -> MutexGuard<'_, Option<Vec<f32>>> {
    // Nothing panics while holding it (a take or a put); a poisoned slot is still consistent.
    slot.lock().unwrap_or_else(|p| p.into_inner())
}

pub(crate) struct LandmarkWorker {
    /// One wake-up per submitted job; `None` only while dropping: closing it ends the loop.
    jobs: Option<Sender<()>>,
    slot: Slot,
    done: Receiver<Done>,
    thread: Option<JoinHandle<()>>,
    /// The input buffer while no job is in flight.
    spare: Option<Vec<f32>>,
}

impl LandmarkWorker {
    /// Starts the thread owning `model`; `input_len` is the model's input tensor length.
    pub(crate) fn spawn(mut model: ModelRunner, input_len: usize) -> Result<Self, HandsError> {
        let (jobs, job_rx) = mpsc::channel::<()>();
        let (done_tx, done) = mpsc::channel::<Done>();
        let slot: Slot = Arc::new(Mutex::new(None));
        let worker_slot = Arc::clone(&slot);
        let thread = std::thread::Builder::new()
            .name("hand-landmarks".into())
            .spawn(move || {
                // Ends when the estimator drops the job sender or stops listening. A wake-up
                // whose job the caller took back finds the slot empty (or the next job, whose
                // own wake-up then finds it empty): one answer per job the worker took.
                for () in job_rx {
                    let Some(input) = lock(&worker_slot).take() else { continue };
                    let output = model(&[&input]);
                    if done_tx.send(Done { input, output }).is_err() {
                        break;
                    }
                }
            })
            .map_err(|source| HandsError::WorkerStart { source })?;
        Ok(Self { jobs: Some(jobs), slot, done, thread: Some(thread), spare: Some(vec![0.0; input_len]) })
    }

    /// The buffer to crop the next job's input into; `None` while a job is in flight or after
    /// the worker died (the buffer went with it).
    pub(crate) fn input_buffer(&mut self) -> Option<&mut Vec<f32>> {
        self.spare.as_mut()
    }

    /// Hands the buffer filled via [`Self::input_buffer`] to the worker.
    pub(crate) fn submit(&mut self) -> Result<(), HandsError> {
        let input = self.spare.take().ok_or_else(|| HandsError::Worker { message: "no free input buffer".into() })?;
        let jobs = self.jobs.as_ref().ok_or_else(|| HandsError::Worker { message: "stopped".into() })?;
        *lock(&self.slot) = Some(input);
        jobs.send(()).map_err(|_| HandsError::Worker { message: "the landmark thread has stopped".into() })
    }

    /// The submitted job's input if the worker has not started it (then no answer will come,
    /// and [`Self::give_back`] returns the buffer after the caller ran it); `None`: the worker
    /// has it, [`Self::collect`] waits for the answer.
    pub(crate) fn take_back(&mut self) -> Option<Vec<f32>> {
        lock(&self.slot).take()
    }

    /// Returns a buffer [`Self::take_back`] gave.
    pub(crate) fn give_back(&mut self, input: Vec<f32>) {
        self.spare = Some(input);
    }

    /// Waits for the submitted job's outputs. A worker that died (its thread ended, e.g. a
    /// panic inside the runtime) is an error, never a panic here.
    pub(crate) fn collect(&mut self) -> Result<Vec<Vec<f32>>, HandsError> {
        let done =
            self.done.recv().map_err(|_| HandsError::Worker { message: "the landmark thread has stopped".into() })?;
        self.spare = Some(done.input);
        done.output.map_err(|source| ModelError::Inference { what: "hand landmark", source }.into())
    }
}

impl Drop for LandmarkWorker {
    fn drop(&mut self) {
        // Closing the job channel ends the loop after any job in flight; a worker that panicked
        // has ended already (join's error is that panic, nothing left to clean up).
        self.jobs = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_jobs_in_order_returns_the_buffer_and_reports_a_dead_worker() {
        let model: ModelRunner = Box::new(|inputs: &[&[f32]]| {
            let x = inputs[0][0];
            if x < 0.0 {
                return Err("negative".into());
            }
            if x > 100.0 {
                panic!("model crashed");
            }
            Ok(vec![vec![x * 2.0]])
        });
        let mut w = LandmarkWorker::spawn(model, 3).unwrap();
        for x in [1.0f32, 2.5] {
            w.input_buffer().unwrap()[0] = x;
            w.submit().unwrap();
            assert!(w.input_buffer().is_none(), "the buffer is with the worker");
            // Wait until the worker has taken it (it cannot be taken back then).
            while lock(&w.slot).is_some() {
                std::thread::yield_now();
            }
            assert!(w.take_back().is_none());
            assert_eq!(w.collect().unwrap(), vec![vec![x * 2.0]]);
            assert_eq!(w.input_buffer().map(|b| b.len()), Some(3));
        }
        // Jobs taken back before the worker ran them get no answer: the next collected answer
        // is the next job's, whichever wake-up the worker takes it on.
        for x in [3.0f32, 4.0] {
            w.input_buffer().unwrap()[0] = x;
            w.submit().unwrap();
            if let Some(buf) = w.take_back() {
                assert_eq!(buf[0], x);
                w.give_back(buf);
            } else {
                assert_eq!(w.collect().unwrap(), vec![vec![x * 2.0]]);
            }
        }
        w.input_buffer().unwrap()[0] = 5.0;
        w.submit().unwrap();
        while lock(&w.slot).is_some() {
            std::thread::yield_now();
        }
        assert_eq!(w.collect().unwrap(), vec![vec![10.0]]);
        // A model error is an inference error; the worker keeps running.
        w.input_buffer().unwrap()[0] = -1.0;
        w.submit().unwrap();
        assert!(matches!(w.collect(), Err(HandsError::Model(ModelError::Inference { .. }))));
        // A panicking model ends the thread: an error, then every later call errors too.
        w.input_buffer().unwrap()[0] = 1000.0;
        w.submit().unwrap();
        assert!(matches!(w.collect(), Err(HandsError::Worker { .. })));
        assert!(w.submit().is_err());
        drop(w);
    }
}
