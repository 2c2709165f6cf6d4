//! DDS helpers: publishing already-encoded CDR through a typed ros2-client Publisher, QoS and
//! name conversion (used by node-kit, `calib play` and the DDS benchmarks).
use serde::ser::SerializeTuple;
use serde::{Serialize, Serializer};

/// A CDR body (without the encapsulation header) that serializes to exactly its bytes: a CDR
/// tuple of `u8` has no length prefix and no padding.
#[derive(Debug, Clone)]
pub struct RawCdrBody(pub Vec<u8>);

impl Serialize for RawCdrBody {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut t = s.serialize_tuple(self.0.len())?;
        for b in &self.0 {
            t.serialize_element(b)?;
        }
        t.end()
    }
}

/// ros2-client QoS of a recorded / offered profile.
pub fn qos_profile(q: calib_bag::Qos) -> ros2_client::QosProfile {
    use calib_bag::{Durability, Reliability};
    use ros2_client::qos::{Durability as D, History, WhenFull};
    let p = ros2_client::QosProfile::publisher_default().history(History::KeepLast { depth: q.depth.max(1) as usize });
    let p = match q.reliability {
        Reliability::Reliable => p.reliability_reliable(WhenFull::Wait(std::time::Duration::from_millis(100))),
        Reliability::BestEffort => p.reliability_best_effort(),
    };
    match q.durability {
        Durability::TransientLocal => p.durability(D::TransientLocal),
        Durability::Volatile => p.durability(D::Volatile),
    }
}

/// `pkg/msg/Type` -> ros2-client type name.
pub fn type_name(ros_name: &str) -> anyhow::Result<ros2_client::MessageTypeName> {
    let mut parts = ros_name.split('/');
    match (parts.next(), parts.next(), parts.next()) {
        (Some(p), Some(_), Some(t)) => Ok(ros2_client::MessageTypeName::new(p, t)),
        (Some(p), Some(t), None) => Ok(ros2_client::MessageTypeName::new(p, t)),
        _ => anyhow::bail!("bad ROS type name {ros_name:?}"),
    }
}

/// A fully qualified topic name as a ros2-client Name.
pub fn name(full: &str) -> anyhow::Result<ros2_client::Name> {
    let (ns, base) = full.rsplit_once('/').ok_or_else(|| anyhow::anyhow!("topic {full:?} is not absolute"))?;
    ros2_client::Name::new(if ns.is_empty() { "/" } else { ns }, base)
        .map_err(|e| anyhow::anyhow!("topic {full:?}: {e:?}"))
}
