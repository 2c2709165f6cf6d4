//! One ros2-client Context per node, honouring the ROS 2 environment variables that
//! ros2-client itself ignores.
use std::net::IpAddr;

use anyhow::{Context as _, Result};
use ros2_client::Context;
use ros2_client::dds::rustdds::DomainParticipantBuilder;

/// What the environment asks of discovery.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DiscoveryEnv {
    /// `ROS_DOMAIN_ID` (default 0).
    pub domain_id: u16,
    /// `ROS_LOCALHOST_ONLY=1` or `ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`: only 127.0.0.1.
    pub localhost_only: bool,
}

impl DiscoveryEnv {
    /// Read the variables through `get` (`std::env::var` in practice).
    pub fn from_lookup(get: impl Fn(&str) -> Option<String>) -> Result<Self> {
        let domain_id = match get("ROS_DOMAIN_ID").filter(|s| !s.trim().is_empty()) {
            Some(s) => s
                .trim()
                .parse::<u16>()
                .ok()
                .filter(|d| *d <= 232)
                .with_context(|| format!("ROS_DOMAIN_ID={s:?} is not a domain id (0..=232)"))?,
            None => 0,
        };
        let localhost_only = get("ROS_LOCALHOST_ONLY").is_some_and(|v| v.trim() == "1")
            || get("ROS_AUTOMATIC_DISCOVERY_RANGE").is_some_and(|v| v.trim().eq_ignore_ascii_case("LOCALHOST"));
        Ok(DiscoveryEnv { domain_id, localhost_only })
    }
    /// From the process environment.
    pub fn from_env() -> Result<Self> {
        Self::from_lookup(|k| std::env::var(k).ok())
    }
}

/// Build a Context for one node from the environment.
pub fn make_context() -> Result<Context> {
    make_context_with(DiscoveryEnv::from_env()?)
}

/// Build a Context with explicit settings.
pub fn make_context_with(env: DiscoveryEnv) -> Result<Context> {
    let mut b = DomainParticipantBuilder::new(env.domain_id);
    if env.localhost_only {
        b = b.with_only_networks([IpAddr::from([127, 0, 0, 1])]);
    }
    let dp = b.build().map_err(|e| anyhow::anyhow!("DDS DomainParticipant (domain {}): {e:?}", env.domain_id))?;
    Context::from_domain_participant(dp).map_err(|e| anyhow::anyhow!("ros2-client Context: {e:?}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn env_mapping() {
        let e = DiscoveryEnv::from_lookup(|k| match k {
            "ROS_DOMAIN_ID" => Some("42".into()),
            "ROS_AUTOMATIC_DISCOVERY_RANGE" => Some("localhost".into()),
            _ => None,
        })
        .unwrap();
        assert_eq!(e, DiscoveryEnv { domain_id: 42, localhost_only: true });
        let e = DiscoveryEnv::from_lookup(|k| (k == "ROS_LOCALHOST_ONLY").then(|| "0".into())).unwrap();
        assert_eq!(e, DiscoveryEnv { domain_id: 0, localhost_only: false });
        assert!(DiscoveryEnv::from_lookup(|k| (k == "ROS_DOMAIN_ID").then(|| "300".into())).is_err());
    }
}
