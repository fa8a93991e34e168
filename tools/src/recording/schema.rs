//! The MCAP layout of a recording: topics, `ros2msg` schemas, the QoS metadata rosbag2
//! writes, the CDR header, and the byte-for-byte view of the `#[repr(C)]` payloads that makes
//! their CDR body.

use backdrive_core::sample::MAX_JOINTS;

/// The MCAP profile: ROS 2 tools (rosbag2, `rosbags`) open only files with this profile.
pub const PROFILE: &str = "ros2";

/// What a recorded channel carries; its index is the channel's place in [`CHANNELS`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Kind {
    /// `SensorSample`s.
    Sensor = 0,
    /// `ActuatorCommand`s.
    Command = 1,
    /// `GroundTruth` of the simulator.
    Truth = 2,
    /// `LoopStats` of the stepped cycles.
    LoopStats = 3,
    /// Control events (swaps, parameter changes, refusals, faults).
    Events = 4,
    /// `sensor_msgs/msg/JointState` from the ground truth.
    JointStates = 5,
}

/// One recorded channel: its short name (in `info`, `backdrive.recording` metadata keys and
/// the topic of recordings before the ROS 2 layout), its topic, and its schema name.
#[derive(Debug, Clone, Copy)]
pub struct ChannelSpec {
    /// What it carries.
    pub kind: Kind,
    /// Short name; also the bare topic older recordings used.
    pub name: &'static str,
    /// The topic, ROS 2 style with a leading slash.
    pub topic: &'static str,
    /// The `ros2msg` schema (type) name.
    pub schema: &'static str,
}

/// Every channel, in channel order.
pub const CHANNELS: [ChannelSpec; 6] = [
    spec(
        Kind::Sensor,
        "sensor",
        "/backdrive/sensor",
        "backdrive_msgs/msg/SensorSample",
    ),
    spec(
        Kind::Command,
        "command",
        "/backdrive/command",
        "backdrive_msgs/msg/ActuatorCommand",
    ),
    spec(
        Kind::Truth,
        "truth",
        "/backdrive/truth",
        "backdrive_msgs/msg/GroundTruth",
    ),
    spec(
        Kind::LoopStats,
        "loop_stats",
        "/backdrive/loop_stats",
        "backdrive_msgs/msg/LoopStats",
    ),
    spec(
        Kind::Events,
        "events",
        "/backdrive/events",
        "backdrive_msgs/msg/ControlEvent",
    ),
    spec(
        Kind::JointStates,
        "joint_states",
        "/joint_states",
        "sensor_msgs/msg/JointState",
    ),
];

const fn spec(
    kind: Kind,
    name: &'static str,
    topic: &'static str,
    schema: &'static str,
) -> ChannelSpec {
    ChannelSpec {
        kind,
        name,
        topic,
        schema,
    }
}

impl Kind {
    /// Its channel.
    pub fn spec(self) -> &'static ChannelSpec {
        &CHANNELS[self as usize]
    }

    /// The channel of a recorded topic: the ROS 2 names, and the bare names of recordings
    /// made before them (`sensor`, `command`, `truth`, `loop_stats`, `events`).
    pub fn of_topic(topic: &str) -> Option<Kind> {
        CHANNELS
            .iter()
            .find(|c| c.topic == topic || (c.kind != Kind::JointStates && c.name == topic))
            .map(|c| c.kind)
    }
}

/// The 4-byte CDR encapsulation header: little-endian plain CDR.
pub(crate) const CDR_LE: [u8; 4] = [0, 1, 0, 0];

/// The QoS rosbag2 records for a topic (`offered_qos_profiles` channel metadata): one
/// reliable, volatile, keep-last publisher with infinite deadline, lifespan and lease. The
/// integers are rmw's enums (history 1 keep last, reliability 1 reliable, durability 2
/// volatile, liveliness 1 automatic), as rosbag2 writes them.
pub const OFFERED_QOS: &str = "- history: 1
  depth: 2048
  reliability: 1
  durability: 2
  deadline:
    sec: 9223372036
    nsec: 854775807
  lifespan:
    sec: 9223372036
    nsec: 854775807
  liveliness: 1
  liveliness_lease_duration:
    sec: 9223372036
    nsec: 854775807
  avoid_ros_namespace_conventions: false
";

const SEP: &str =
    "================================================================================";

/// The `ros2msg` text of a channel's schema: the message, then each nested type after a
/// separator line and `MSG: <type>`, as rosbag2 writes it.
pub fn schema_text(kind: Kind) -> String {
    let n = MAX_JOINTS;
    match kind {
        Kind::Sensor => format!(
            "uint64 cycle\nfloat64 time\nuint32 joint_count\nuint32 status\nbackdrive_msgs/JointSensor[{n}] joints\n{SEP}\nMSG: backdrive_msgs/JointSensor\nfloat64 motor_angle\nfloat64 load_angle\nfloat64 motor_torque\nfloat64 force\n"
        ),
        Kind::Command => format!(
            "uint64 cycle\nuint64 controller_id\nuint32 joint_count\nuint32 status\nfloat64[{n}] torque_ref\nfloat64[{}] diag\n",
            n * backdrive_core::sample::DIAG_SLOTS
        ),
        Kind::Truth => format!(
            "uint64 cycle\nfloat64 time\nuint32 joint_count\nuint32 reserved\nbackdrive_msgs/JointTruth[{n}] joints\n{SEP}\nMSG: backdrive_msgs/JointTruth\nfloat64 theta_m\nfloat64 theta_l\nfloat64 omega_m\nfloat64 omega_l\nfloat64 torque_motor\nfloat64 shaft_torque\nfloat64 d_l\nfloat64 omega_model\n"
        ),
        Kind::LoopStats => "uint64 cycle\nuint64 t_start_ns\nuint64 compute_ns\nuint64 lateness_ns\nuint32 flags\nuint32 skipped\n".into(),
        Kind::Events => "# A swap, parameter change, refusal or fault.\nuint64 cycle\nuint32 kind_code\nstring kind\nstring plugin\nstring detail\n".into(),
        Kind::JointStates => format!(
            "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n{SEP}\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n{SEP}\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
        ),
    }
}

pub use bytemuck::{Pod, bytes_of};

/// A POD value from exactly `size_of::<T>()` bytes (any alignment), `None` for another size.
pub fn from_bytes<T: Pod>(b: &[u8]) -> Option<T> {
    bytemuck::try_pod_read_unaligned(b).ok()
}

#[cfg(test)]
mod tests {
    use super::*;
    use backdrive_core::sample::{LoopStats, SensorSample};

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
    fn topics_resolve_under_their_ros2_and_their_old_names() {
        for c in &CHANNELS {
            assert_eq!(Kind::of_topic(c.topic), Some(c.kind));
            assert!(c.topic.starts_with('/'), "{}", c.topic);
            assert_eq!(c.kind.spec().name, c.name);
        }
        assert_eq!(Kind::of_topic("sensor"), Some(Kind::Sensor));
        assert_eq!(Kind::of_topic("events"), Some(Kind::Events));
        assert_eq!(Kind::of_topic("loop_stats"), Some(Kind::LoopStats));
        assert_eq!(Kind::of_topic("joint_states"), None, "never a bare topic");
        assert_eq!(Kind::of_topic("/other"), None);
    }

    #[test]
    fn bytes_of_the_wrong_size_are_refused() {
        let s = SensorSample::default();
        assert!(from_bytes::<SensorSample>(&bytes_of(&s)[1..]).is_none());
        assert!(from_bytes::<LoopStats>(bytes_of(&s)).is_none());
    }
}
