//! One policy for every command that reads images or video (`mimic launch` / `mimic-capture`,
//! `mimic landmarks`, `mimic eval`, `mimic models calibrate`):
//!
//! - an input that cannot be read (missing, not an image, truncated or corrupt data, a video
//!   that does not open) is **skipped**, with a warning that names the file and the reason, and
//!   counted; a video that breaks off keeps the frames decoded before the break and counts as
//!   skipped from there;
//! - the command **fails** when no input at all could be read (it did none of its work);
//! - with `--strict` the first unreadable input stops the command with an error.
//!
//! A truncated JPEG is unreadable (libjpeg-turbo would pad it with grey and only warn; see
//! [`crate::jpeg`]). Commands keep one [`InputTally`] per run and call [`InputTally::finish`]
//! at the end.

use std::fmt::Display;

/// Whether the first unreadable input stops the command (`--strict`) or is skipped.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct InputPolicy {
    pub strict: bool,
}

impl InputPolicy {
    pub const SKIP: Self = Self { strict: false };
    pub const STRICT: Self = Self { strict: true };
}

/// Why a run over inputs stopped or failed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum InputError {
    #[error("{path}: {reason} (stopped at the first unreadable input because of --strict; without it, unreadable inputs are skipped with a warning)")]
    Strict { path: String, reason: String },
    #[error("none of the {skipped} inputs could be read; the first, {first_path}: {first_reason}")]
    NothingRead { skipped: usize, first_path: String, first_reason: String },
}

/// An input that was skipped, and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SkippedInput {
    pub path: String,
    pub reason: String,
}

/// What a run over inputs read and skipped, under one [`InputPolicy`].
#[derive(Debug, Clone, Default)]
pub struct InputTally {
    policy: InputPolicy,
    /// Inputs (images, or a video's frames) read and decoded.
    read: usize,
    skipped: Vec<SkippedInput>,
}

impl InputTally {
    pub fn new(policy: InputPolicy) -> Self {
        Self { policy, read: 0, skipped: Vec::new() }
    }

    pub fn policy(&self) -> InputPolicy {
        self.policy
    }

    /// One input (an image, a video frame) was read.
    pub fn read_one(&mut self) {
        self.read += 1;
    }

    pub fn read(&self) -> usize {
        self.read
    }

    pub fn skipped(&self) -> &[SkippedInput] {
        &self.skipped
    }

    /// `path` could not be read for `reason`: warned and counted; under `--strict` the error to
    /// stop with.
    pub fn skip(&mut self, path: impl Display, reason: impl Display) -> Result<(), InputError> {
        let (path, reason) = (path.to_string(), reason.to_string());
        if self.policy.strict {
            return Err(InputError::Strict { path, reason });
        }
        tracing::warn!("skipped {path}: {reason}");
        self.skipped.push(SkippedInput { path, reason });
        Ok(())
    }

    /// The end of the run: an error when inputs were given but none could be read; otherwise
    /// a warning with the count of skipped inputs, if any.
    pub fn finish(&self) -> Result<(), InputError> {
        match self.skipped.first() {
            Some(first) if self.read == 0 => Err(InputError::NothingRead {
                skipped: self.skipped.len(),
                first_path: first.path.clone(),
                first_reason: first.reason.clone(),
            }),
            Some(_) => {
                tracing::warn!(
                    "{} unreadable input(s) skipped, {} read (--strict stops at the first instead)",
                    self.skipped.len(),
                    self.read
                );
                Ok(())
            }
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn skipped_inputs_are_counted_and_a_run_that_read_nothing_fails() {
        let mut tally = InputTally::new(InputPolicy::SKIP);
        tally.skip("a.jpg", "truncated").unwrap();
        tally.skip("b.jpg", "no such file").unwrap();
        let e = tally.finish().unwrap_err();
        assert_eq!(
            e,
            InputError::NothingRead { skipped: 2, first_path: "a.jpg".into(), first_reason: "truncated".into() }
        );
        assert!(e.to_string().contains("none of the 2 inputs could be read"), "{e}");
        tally.read_one();
        assert!(tally.finish().is_ok());
        assert_eq!(tally.skipped().len(), 2);
    }

    #[test]
    fn strict_stops_at_the_first_and_says_how_to_skip_instead() {
        let mut tally = InputTally::new(InputPolicy::STRICT);
        let e = tally.skip("a.jpg", "truncated").unwrap_err();
        assert!(e.to_string().starts_with("a.jpg: truncated") && e.to_string().contains("--strict"), "{e}");
        assert!(tally.skipped().is_empty());
    }

    #[test]
    fn no_input_at_all_is_not_an_input_error() {
        assert!(InputTally::new(InputPolicy::SKIP).finish().is_ok());
    }
}
