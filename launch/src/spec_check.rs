//! The launcher's own look at a plant's spec when the plant comes up: a spec no node can use is
//! the plant's fault, named as such, before the nodes that read it die of it one after another.

use std::time::Duration;

use timeless_msgs::{decode, encode, EpisodeRequest, Header, Keys, PlantSpec};
use tokio::sync::mpsc::UnboundedSender;

use crate::machine::LaunchIn;

/// The keys of plant node `node` (`plant`, or a fleet's `robot/<i>/plant`).
fn plant_keys(keys: &Keys, node: &str) -> Keys {
    let robot = node.strip_prefix("robot/").and_then(|r| r.split_once('/')).and_then(|(i, _)| i.parse().ok());
    robot.map_or_else(|| keys.clone(), |i| keys.robot(i))
}

/// Asks plant `node` for its spec; sends a [`LaunchIn::SpecInvalid`] if the reply does not
/// decode. No reply (a plant that stops answering) is left to the liveliness and exit checks.
pub async fn check_spec(session: zenoh::Session, keys: Keys, node: String, events: UnboundedSender<LaunchIn>) {
    let service = plant_keys(&keys, &node).spec();
    let request = EpisodeRequest { header: Header::new(0, 0.0), episode: 0 };
    for _ in 0..10 {
        let Ok(replies) =
            session.get(service.key()).payload(encode(&request)).timeout(Duration::from_millis(500)).await
        else {
            return;
        };
        while let Ok(reply) = replies.recv_async().await {
            let Ok(sample) = reply.result() else { continue };
            if let Err(e) = decode::<PlantSpec>(&sample.payload().to_bytes()) {
                let _ = events.send(LaunchIn::SpecInvalid { node, why: e.to_string() });
            }
            return;
        }
        // Its token can come before its queryable: ask again.
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fleet_robots_plant_is_asked_under_its_robots_keys() {
        let keys = Keys::new("t").unwrap();
        assert_eq!(plant_keys(&keys, "plant").spec().key(), "timeless/t/plant/spec");
        assert_eq!(plant_keys(&keys, "robot/3/plant").spec().key(), "timeless/t/robot/3/plant/spec");
    }
}
