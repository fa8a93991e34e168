//! The MCAP layout of a recording: topics, `ros2msg` schemas, the CDR header, and the
//! byte-for-byte view of the `#[repr(C)]` payloads that makes their CDR body.

use backdrive_core::sample::{ActuatorCommand, GroundTruth, LoopStats, MAX_JOINTS, SensorSample};

/// Topics, in channel order.
pub const TOPICS: [&str; 5] = ["sensor", "command", "truth", "loop_stats", "events"];

/// The 4-byte CDR encapsulation header: little-endian plain CDR.
pub(crate) const CDR_LE: [u8; 4] = [0, 1, 0, 0];

/// The JSON schema of the `events` channel.
pub(crate) const EVENT_SCHEMA: &[u8] = br#"{"type":"object","properties":{"cycle":{"type":"integer"},"kind":{"type":"string"},"detail":{"type":"object"}}}"#;

/// Schema name and `ros2msg` text of the CDR topics, in [`TOPICS`] order.
pub(crate) fn schemas() -> [(&'static str, String); 4] {
    let n = MAX_JOINTS;
    let sep = "================================================================================";
    [
        (
            "backdrive_msgs/msg/SensorSample",
            format!(
                "uint64 cycle\nfloat64 time\nuint32 joint_count\nuint32 status\nbackdrive_msgs/JointSensor[{n}] joints\n{sep}\nMSG: backdrive_msgs/JointSensor\nfloat64 motor_angle\nfloat64 load_angle\nfloat64 motor_torque\nfloat64 force\n"
            ),
        ),
        (
            "backdrive_msgs/msg/ActuatorCommand",
            format!(
                "uint64 cycle\nuint64 controller_id\nuint32 joint_count\nuint32 status\nfloat64[{n}] torque_ref\nfloat64[{}] diag\n",
                n * backdrive_core::sample::DIAG_SLOTS
            ),
        ),
        (
            "backdrive_msgs/msg/GroundTruth",
            format!(
                "uint64 cycle\nfloat64 time\nuint32 joint_count\nuint32 reserved\nbackdrive_msgs/JointTruth[{n}] joints\n{sep}\nMSG: backdrive_msgs/JointTruth\nfloat64 theta_m\nfloat64 theta_l\nfloat64 omega_m\nfloat64 omega_l\nfloat64 torque_motor\nfloat64 shaft_torque\nfloat64 d_l\nfloat64 omega_model\n"
            ),
        ),
        (
            "backdrive_msgs/msg/LoopStats",
            "uint64 cycle\nuint64 t_start_ns\nuint64 compute_ns\nuint64 lateness_ns\nuint32 flags\nuint32 skipped\n".to_string(),
        ),
    ]
}

/// Plain-old-data payloads that can be copied to and from bytes.
///
/// # Safety
/// Implementors are `#[repr(C)]`, contain only integers and floats, and have no padding, so
/// every byte pattern of their size is a valid value.
pub unsafe trait Pod: Copy + Default {}
// SAFETY: repr(C), only u64/f64/u32 fields, sizes are multiples of 8 without padding.
unsafe impl Pod for SensorSample {}
// SAFETY: as above.
unsafe impl Pod for ActuatorCommand {}
// SAFETY: as above.
unsafe impl Pod for GroundTruth {}
// SAFETY: as above.
unsafe impl Pod for LoopStats {}

/// The bytes of a POD value.
pub fn bytes_of<T: Pod>(v: &T) -> &[u8] {
    // SAFETY: T is Pod: initialised, no padding; the slice covers exactly the value.
    unsafe { std::slice::from_raw_parts((v as *const T).cast::<u8>(), std::mem::size_of::<T>()) }
}

/// A POD value from exactly `size_of::<T>()` bytes.
pub fn from_bytes<T: Pod>(b: &[u8]) -> Option<T> {
    if b.len() != std::mem::size_of::<T>() {
        return None;
    }
    // SAFETY: length checked; T is Pod so any bit pattern is valid; read_unaligned handles
    // the buffer's alignment.
    Some(unsafe { std::ptr::read_unaligned(b.as_ptr().cast::<T>()) })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_payload_round_trips_through_its_bytes() {
        let mut s = SensorSample {
            cycle: 42,
            time: 0.125,
            joint_count: 1,
            status: 3,
            ..Default::default()
        };
        s.joints[0].force = -7.5;
        let b = bytes_of(&s);
        assert_eq!(b.len(), std::mem::size_of::<SensorSample>());
        let back: SensorSample = from_bytes(b).unwrap();
        assert_eq!((back.cycle, back.time, back.status), (42, 0.125, 3));
        assert_eq!(back.joints[0].force, -7.5);
    }

    #[test]
    fn bytes_of_the_wrong_size_are_refused() {
        let s = SensorSample::default();
        assert!(from_bytes::<SensorSample>(&bytes_of(&s)[1..]).is_none());
        assert!(from_bytes::<LoopStats>(bytes_of(&s)).is_none());
    }
}
