//! [`MetaSample`]: the fixed-layout samples of `mimic_common::samples` that carry `SampleMeta`,
//! which is what the sample ports publish (and stamp) and subscribe to.

use std::fmt::Debug;

use iceoryx2::prelude::ZeroCopySend;
use mimic_common::{ArmAngles, BridgeReceipt, HandLandmarks, MotorGoals, PoseLandmarks, RobotState, SampleMeta};

/// A fixed-layout sample that carries [`SampleMeta`].
pub trait MetaSample: Debug + Copy + ZeroCopySend + 'static {
    fn meta(&self) -> &SampleMeta;
    fn meta_mut(&mut self) -> &mut SampleMeta;
}

macro_rules! impl_meta_sample {
    ($($t:ty),*) => {$(
        impl MetaSample for $t {
            fn meta(&self) -> &SampleMeta { &self.meta }
            fn meta_mut(&mut self) -> &mut SampleMeta { &mut self.meta }
        }
    )*};
}
pub(crate) use impl_meta_sample;

impl_meta_sample!(PoseLandmarks, HandLandmarks, ArmAngles, MotorGoals, RobotState, BridgeReceipt);
