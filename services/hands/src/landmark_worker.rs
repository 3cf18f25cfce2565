//! A persistent thread running a second session of the hand landmark model, so a frame's second
//! hand ROI is inferred while the caller runs the first (`landmark_workers = 2`). The caller
//! crops and decodes; only the model run (~6.6 ms of the ~7 ms per ROI) moves to the worker. The
//! crop travels over a channel and comes back with the outputs, so no buffer is allocated per
//! frame. At most one job is in flight: [`LandmarkWorker::submit`] then [`LandmarkWorker::collect`].

use std::sync::mpsc::{self, Receiver, Sender};
use std::thread::JoinHandle;

use crate::estimator::{HandsError, ModelRunner};

/// The worker's answer: the input buffer back, and the model's outputs or its error.
struct Done {
    input: Vec<f32>,
    output: Result<Vec<Vec<f32>>, String>,
}

pub(crate) struct LandmarkWorker {
    /// `None` only while dropping: closing it ends the worker's loop.
    jobs: Option<Sender<Vec<f32>>>,
    done: Receiver<Done>,
    thread: Option<JoinHandle<()>>,
    /// The input buffer while no job is in flight.
    spare: Option<Vec<f32>>,
}

impl LandmarkWorker {
    /// Starts the thread owning `model`; `input_len` is the model's input tensor length.
    pub(crate) fn spawn(mut model: ModelRunner, input_len: usize) -> Result<Self, HandsError> {
        let (jobs, job_rx) = mpsc::channel::<Vec<f32>>();
        let (done_tx, done) = mpsc::channel::<Done>();
        let thread = std::thread::Builder::new()
            .name("hand-landmarks".into())
            .spawn(move || {
                // Ends when the estimator drops the job sender or stops listening.
                for input in job_rx {
                    let output = model(&[&input]);
                    if done_tx.send(Done { input, output }).is_err() {
                        break;
                    }
                }
            })
            .map_err(|e| HandsError::Worker { message: format!("cannot start the landmark thread: {e}") })?;
        Ok(Self { jobs: Some(jobs), done, thread: Some(thread), spare: Some(vec![0.0; input_len]) })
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
        jobs.send(input).map_err(|_| HandsError::Worker { message: "the landmark thread has stopped".into() })
    }

    /// Waits for the submitted job's outputs. A worker that died (its thread ended, e.g. a
    /// panic inside the runtime) is an error, never a panic here.
    pub(crate) fn collect(&mut self) -> Result<Vec<Vec<f32>>, HandsError> {
        let done =
            self.done.recv().map_err(|_| HandsError::Worker { message: "the landmark thread has stopped".into() })?;
        self.spare = Some(done.input);
        done.output.map_err(|message| HandsError::Inference { what: "hand landmark", message })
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
            assert_eq!(w.collect().unwrap(), vec![vec![x * 2.0]]);
            assert_eq!(w.input_buffer().map(|b| b.len()), Some(3));
        }
        // A model error is an inference error; the worker keeps running.
        w.input_buffer().unwrap()[0] = -1.0;
        w.submit().unwrap();
        assert!(matches!(w.collect(), Err(HandsError::Inference { .. })));
        // A panicking model ends the thread: an error, then every later call errors too.
        w.input_buffer().unwrap()[0] = 1000.0;
        w.submit().unwrap();
        assert!(matches!(w.collect(), Err(HandsError::Worker { .. })));
        assert!(w.submit().is_err());
        drop(w);
    }
}
