//! Where a collection's scenes come from: drawn in a seeded order over the split, or the
//! scenes of the given start states; and each scene's episode generator.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use roamflow_world::SceneFamily;

use super::config::StartState;

/// Where the scenes and their episodes come from.
pub(super) enum Scenes {
    /// Scene `k` is the split index `order.index(k)`; episodes are drawn.
    Drawn(SceneOrder),
    /// Scene `k` is the `k`-th group's seed, with that group's start states.
    Given(Vec<(u64, Vec<StartState>)>),
}

/// The given starts grouped by scene, scenes in order of first appearance.
pub(super) fn group_by_scene(starts: &[StartState]) -> Vec<(u64, Vec<StartState>)> {
    let mut groups: Vec<(u64, Vec<StartState>)> = Vec::new();
    for s in starts {
        match groups.iter_mut().find(|(seed, _)| *seed == s.scene_seed) {
            Some((_, list)) => list.push(*s),
            None => groups.push((s.scene_seed, vec![*s])),
        }
    }
    groups
}

/// The split index of the `k`-th scene: `(offset + k * stride) mod n`, with `offset` and
/// `stride` drawn from the collection seed and `stride` coprime with `n`, so the first
/// `n` scenes are all different and a seed always gives the same sequence.
#[derive(Clone, Copy, Debug)]
pub(super) struct SceneOrder {
    n: u64,
    offset: u64,
    stride: u64,
}

impl SceneOrder {
    pub(super) fn new(seed: u64, n: u64) -> Self {
        let offset = splitmix64(seed) % n;
        let mut stride = (splitmix64(seed ^ 0x5851_F42D_4C95_7F2D) % n).max(1);
        while gcd(stride, n) != 1 {
            stride = stride % (n - 1).max(1) + 1;
        }
        Self { n, offset, stride }
    }

    pub(super) fn index(&self, k: usize) -> u64 {
        ((self.offset as u128 + k as u128 * self.stride as u128) % self.n as u128) as u64
    }
}

fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn gcd(mut a: u64, mut b: u64) -> u64 {
    while b != 0 {
        (a, b) = (b, a % b);
    }
    a
}

/// The episode generator of one scene: ChaCha8 keyed by collection seed, family and scene
/// seed, so a scene's episodes do not depend on which other scenes were drawn.
pub(super) fn scene_rng(seed: u64, family: SceneFamily, scene_seed: u64) -> ChaCha8Rng {
    let mut key = [0u8; 32];
    key[..8].copy_from_slice(&seed.to_le_bytes());
    key[8..16].copy_from_slice(&scene_seed.to_le_bytes());
    let tag = family.name().as_bytes();
    let len = tag.len().min(8);
    key[16..16 + len].copy_from_slice(&tag[..len]);
    key[24..].copy_from_slice(b"episodes");
    ChaCha8Rng::from_seed(key)
}
