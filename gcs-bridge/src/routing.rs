//! Routing by MAVLink's rules (mavlink devguide `routing.md`, as mavlink-router applies them):
//! learn which (sysid, compid) live behind each link, send broadcast to every link but the
//! origin, addressed frames only where the target lives, never back where the source lives.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, DefaultHasher, Hash, Hasher};
use std::time::{Duration, Instant};

/// One link of the router: a serial port, a TCP connection, a UDP client or one UDP peer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
pub struct LinkId(pub u32);

/// A map keyed by [`LinkId`]. Ids are handed out by the hub, never chosen by a peer, so a
/// multiplicative hash is safe here, and it is far cheaper than SipHash on the per-frame path
/// (a frame to three stations looks links up a dozen times).
pub type LinkMap<V> = HashMap<LinkId, V, BuildHasherDefault<LinkHasher>>;

/// The hasher of [`LinkMap`] (Fibonacci hashing of the id).
#[derive(Debug, Default)]
pub struct LinkHasher(u64);

impl Hasher for LinkHasher {
    fn finish(&self) -> u64 {
        self.0
    }

    fn write(&mut self, bytes: &[u8]) {
        // Not reached by `LinkId`, which hashes as one u32; kept correct for any key.
        for &b in bytes {
            self.write_u32(b.into());
        }
    }

    fn write_u32(&mut self, n: u32) {
        self.0 = (self.0 ^ u64::from(n)).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    }
}

/// A (system id, component id) pair.
pub type Address = (u8, u8);

#[derive(Debug)]
struct Link {
    id: LinkId,
    group: Option<u32>,
    /// Configured by the operator with a fixed peer (serial, UDP or TCP client) rather than
    /// learned from whoever sent a datagram or connected (UDP server peers, TCP server clients).
    fixed: bool,
    systems: Vec<Address>,
}

impl Link {
    fn has(&self, addr: Address) -> bool {
        self.systems.contains(&addr)
    }

    fn has_system(&self, sysid: u8) -> bool {
        self.systems.iter().any(|&(s, _)| s == sysid)
    }
}

/// The routing table: links and the addresses learned behind each.
#[derive(Debug, Default)]
#[repr(C)]
pub struct Router {
    /// The last route worked out, `(origin, source, target)` and its links: a radio's frames
    /// come one source after another to the same target, and the answer only changes when the
    /// table does (a link added, removed or learning an address, which forget it), so the
    /// scan of every link's addresses is done once, not per frame. (First: the one field a
    /// repeated route reads.)
    last: Option<((LinkId, Address, Address), Vec<LinkId>)>,
    links: Vec<Link>,
}

impl Router {
    /// Adds a link; links sharing a `group` are parallel paths to the same place, so traffic is
    /// never passed between them.
    pub fn add_link(&mut self, id: LinkId, group: Option<u32>) {
        self.push(id, group, true);
    }

    /// Adds a link learned from a peer (a UDP server's sender, a TCP server's client): anyone
    /// can open one, so it may not claim an address that lives behind a configured link.
    pub fn add_peer_link(&mut self, id: LinkId, group: Option<u32>) {
        self.push(id, group, false);
    }

    fn push(&mut self, id: LinkId, group: Option<u32>, fixed: bool) {
        self.last = None;
        self.links.push(Link {
            id,
            group,
            fixed,
            systems: Vec::new(),
        });
    }

    /// Removes a link and everything learned behind it.
    pub fn remove_link(&mut self, id: LinkId) {
        self.last = None;
        self.links.retain(|l| l.id != id);
        // Memory returns when peers go (a flood of peers must not leave a large table behind).
        if self.links.capacity() > 64 && self.links.len() < self.links.capacity() / 4 {
            self.links.shrink_to(self.links.len() * 2);
        }
    }

    /// Learns `source` behind `origin` and says which links the frame goes to.
    ///
    /// Routes are only ever added: a frame never takes a route away from another link (a
    /// system seen behind two links gets its frames on both). The one exception protects
    /// configured links from spoofing: a frame from a learned peer whose source lives behind a
    /// configured link (outside the origin's group) is refused (`None`, nothing learned), and
    /// a configured link that learns a source takes it from learned peers.
    ///
    /// The answer is the memo's own list, lent, not copied out: a radio's frames repeat the
    /// last route, and the copy was two more cache lines and a `memcpy` per frame.
    #[inline]
    pub fn route(&mut self, origin: LinkId, source: Address, target: Address) -> Option<&[LinkId]> {
        let key = (origin, source, target);
        if matches!(&self.last, Some((k, _)) if *k == key) {
            return self.last.as_ref().map(|(_, links)| links.as_slice());
        }
        self.route_afresh(key)
    }

    /// [`Router::route`] worked out from the table, remembered for the next frame.
    #[inline(never)]
    fn route_afresh(&mut self, key: (LinkId, Address, Address)) -> Option<&[LinkId]> {
        let (origin, source, target) = key;
        // The memo's vector is kept, so remembering allocates only when the answer grows.
        let mut out = self.last.take().map(|(_, v)| v).unwrap_or_default();
        out.clear();
        let Some(from) = self.links.iter().position(|l| l.id == origin) else {
            return Some(&[]);
        };
        let origin_group = self.links[from].group;
        if source.0 != 0 && !self.links[from].has(source) {
            let elsewhere =
                |l: &Link| l.id != origin && (origin_group.is_none() || l.group != origin_group);
            if self.links[from].fixed {
                for l in self.links.iter_mut().filter(|l| !l.fixed && elsewhere(l)) {
                    l.systems.retain(|&a| a != source);
                }
            } else if self
                .links
                .iter()
                .any(|l| l.fixed && elsewhere(l) && l.has(source))
            {
                return None;
            }
            self.links[from].systems.push(source);
        }
        // A component nobody has announced yet (a camera before its first heartbeat) is
        // reached through whichever link holds its system.
        let exact = target.1 != 0 && self.links.iter().any(|l| l.has(target));
        for link in &self.links {
            let same_place =
                link.id == origin || (origin_group.is_some() && link.group == origin_group);
            if same_place || link.has(source) {
                continue;
            }
            let wanted = match target {
                (0, _) => true,
                (sys, 0) => link.has_system(sys),
                addr if exact => link.has(addr),
                (sys, _) => link.has_system(sys),
            };
            if wanted {
                out.push(link.id);
            }
        }
        let (_, links) = self.last.insert((key, out));
        Some(links)
    }
}

/// Drops identical frames that arrive again within a window, as over redundant links.
#[derive(Debug)]
pub struct Dedup {
    window: Duration,
    seen: HashMap<u64, Instant>,
    next_prune: usize,
}

impl Dedup {
    /// A de-duplicator with the given window.
    pub fn new(window: Duration) -> Self {
        Dedup {
            window,
            seen: HashMap::new(),
            next_prune: 1024,
        }
    }

    /// Whether `frame` was already seen within the window; records it if not.
    #[inline(never)]
    pub fn is_duplicate(&mut self, frame: &[u8], now: Instant) -> bool {
        let mut h = DefaultHasher::new();
        frame.hash(&mut h);
        let key = h.finish();
        if let Some(&at) = self.seen.get(&key)
            && now.saturating_duration_since(at) < self.window
        {
            return true;
        }
        self.seen.insert(key, now);
        if self.seen.len() >= self.next_prune {
            let window = self.window;
            self.seen
                .retain(|_, &mut at| now.saturating_duration_since(at) < window);
            // Prune again when the live set has doubled, so pruning stays amortised O(1).
            self.next_prune = (self.seen.len() * 2).max(1024);
        }
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const VEHICLE: Address = (1, 1);

    fn router(links: &[(u32, Option<u32>)]) -> Router {
        let mut r = Router::default();
        for &(id, g) in links {
            r.add_link(LinkId(id), g);
        }
        r
    }

    fn route(r: &mut Router, origin: u32, src: Address, target: Address) -> Vec<u32> {
        let out = r.route(LinkId(origin), src, target).unwrap_or_default();
        out.iter().map(|l| l.0).collect()
    }

    #[test]
    fn broadcast_goes_everywhere_but_the_origin() {
        let mut r = router(&[(0, None), (1, None), (2, None)]);
        assert_eq!(route(&mut r, 0, VEHICLE, (0, 0)), vec![1, 2]);
    }

    #[test]
    fn addressed_frames_go_only_where_the_target_lives() {
        let mut r = router(&[(0, None), (1, None), (2, None)]);
        route(&mut r, 0, VEHICLE, (0, 0));
        route(&mut r, 1, (255, 190), (0, 0));
        route(&mut r, 2, (254, 190), (0, 0));
        assert_eq!(route(&mut r, 1, (255, 190), (1, 1)), vec![0]);
        assert_eq!(route(&mut r, 0, VEHICLE, (254, 190)), vec![2]);
        assert_eq!(route(&mut r, 0, VEHICLE, (254, 0)), vec![2]);
        // A component not yet heard from is reached through its system's link.
        assert_eq!(route(&mut r, 1, (255, 190), (1, 100)), vec![0]);
        // Nobody has system 7: nowhere.
        assert!(route(&mut r, 1, (255, 190), (7, 1)).is_empty());
    }

    #[test]
    fn never_sends_a_frame_back_where_its_source_lives() {
        let mut r = router(&[(0, None), (1, None)]);
        route(&mut r, 0, VEHICLE, (0, 0));
        // The vehicle's own frame echoed in by a misconfigured peer on link 1 stops there.
        assert!(route(&mut r, 1, VEHICLE, (0, 0)).is_empty());
    }

    #[test]
    fn a_repeated_route_follows_the_table_as_it_changes() {
        let mut r = router(&[(0, None), (1, None)]);
        assert_eq!(route(&mut r, 0, VEHICLE, (255, 0)), Vec::<u32>::new());
        // The same frame again, after a station's link came and announced system 255.
        r.add_link(LinkId(2), None);
        assert_eq!(route(&mut r, 0, VEHICLE, (0, 0)), vec![1, 2]);
        route(&mut r, 2, (255, 190), (0, 0));
        assert_eq!(route(&mut r, 0, VEHICLE, (255, 0)), vec![2]);
        assert_eq!(route(&mut r, 0, VEHICLE, (255, 0)), vec![2]);
        // ... and after it went.
        r.remove_link(LinkId(2));
        assert!(route(&mut r, 0, VEHICLE, (255, 0)).is_empty());
        assert_eq!(route(&mut r, 0, VEHICLE, (0, 0)), vec![1]);
        assert_eq!(route(&mut r, 0, VEHICLE, (0, 0)), vec![1]);
    }

    #[test]
    fn groups_are_not_bridged_to_each_other() {
        let mut r = router(&[(0, Some(1)), (1, Some(1)), (2, None)]);
        assert_eq!(route(&mut r, 0, VEHICLE, (0, 0)), vec![2]);
    }

    #[test]
    fn removed_links_forget_what_they_learned() {
        let mut r = router(&[(0, None), (1, None)]);
        route(&mut r, 1, (255, 190), (0, 0));
        r.remove_link(LinkId(1));
        assert!(route(&mut r, 0, VEHICLE, (255, 190)).is_empty());
    }

    const GCS: Address = (255, 190);

    #[test]
    fn a_spoofed_frame_from_a_peer_steals_no_route() {
        // Link 0: the vehicle behind a configured link; 1: the real GCS, 2: a stranger, both
        // peers of a UDP server.
        let mut r = router(&[(0, None)]);
        r.add_peer_link(LinkId(1), None);
        r.add_peer_link(LinkId(2), None);
        route(&mut r, 0, VEHICLE, (0, 0));
        route(&mut r, 1, GCS, (0, 0));
        // The stranger claims to be the vehicle: refused, nothing learned.
        assert!(r.route(LinkId(2), VEHICLE, (0, 0)).is_none());
        // It claims to be the GCS: learned behind it too, but the GCS keeps its routes.
        assert_eq!(route(&mut r, 2, GCS, (0, 0)), vec![0]);
        assert_eq!(route(&mut r, 1, GCS, (1, 1)), vec![0]);
        assert!(route(&mut r, 0, VEHICLE, (255, 190)).contains(&1));
        assert!(route(&mut r, 0, VEHICLE, (0, 0)).contains(&1));
        // Commands for the vehicle still go only to the vehicle's link.
        assert_eq!(route(&mut r, 1, GCS, (1, 0)), vec![0]);
    }

    #[test]
    fn a_configured_link_takes_its_source_back_from_peers() {
        let mut r = router(&[(0, None)]);
        r.add_peer_link(LinkId(1), None);
        r.add_peer_link(LinkId(2), None);
        route(&mut r, 1, GCS, (0, 0));
        // A stranger claims the vehicle before the vehicle has spoken.
        route(&mut r, 2, VEHICLE, (0, 0));
        route(&mut r, 0, VEHICLE, (0, 0));
        // The GCS's commands now go to the vehicle only, and the stranger gets its telemetry
        // no longer claimed.
        assert_eq!(route(&mut r, 1, GCS, (1, 1)), vec![0]);
        assert!(r.route(LinkId(2), VEHICLE, (0, 0)).is_none());
    }

    #[test]
    fn removing_many_links_gives_the_table_back() {
        let mut r = Router::default();
        for i in 0..3000 {
            r.add_peer_link(LinkId(i), None);
        }
        for i in 1..3000 {
            r.remove_link(LinkId(i));
        }
        assert!(r.links.capacity() < 100, "{}", r.links.capacity());
    }

    #[test]
    fn dedup_drops_repeats_inside_the_window_only() {
        let t0 = Instant::now();
        let mut d = Dedup::new(Duration::from_millis(100));
        assert!(!d.is_duplicate(b"abc", t0));
        assert!(d.is_duplicate(b"abc", t0 + Duration::from_millis(50)));
        assert!(!d.is_duplicate(b"abd", t0 + Duration::from_millis(50)));
        assert!(!d.is_duplicate(b"abc", t0 + Duration::from_millis(150)));
    }
}
