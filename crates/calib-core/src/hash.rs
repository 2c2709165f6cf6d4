//! A fast hasher for the small integer keys of voxel grids, ray ids and pixel caches.
//!
//! `std`'s default SipHash is built to resist hash flooding; our keys are our own voxel / cell
//! coordinates, where it was a quarter of the LiDAR sphere detection's time. Nothing may depend on
//! the iteration order of these maps (sort the keys where order matters).
use std::collections::{HashMap, HashSet};
use std::hash::{BuildHasherDefault, Hasher};

/// A multiply-rotate hasher for integer keys (not DoS-resistant: use it for keys the program
/// makes itself).
#[derive(Debug, Default, Clone, Copy)]
pub struct IntHasher(u64);

impl Hasher for IntHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for b in bytes {
            self.write_u64(u64::from(*b));
        }
    }
    fn write_u64(&mut self, v: u64) {
        self.0 = (self.0.rotate_left(5) ^ v).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
    }
    fn write_i64(&mut self, v: i64) {
        self.write_u64(v as u64);
    }
    fn write_u32(&mut self, v: u32) {
        self.write_u64(u64::from(v));
    }
    fn write_i32(&mut self, v: i32) {
        self.write_u64(v as u64);
    }
    fn write_usize(&mut self, v: usize) {
        self.write_u64(v as u64);
    }
}

/// A `HashMap` with [`IntHasher`].
pub type IntHashMap<K, V> = HashMap<K, V, BuildHasherDefault<IntHasher>>;
/// A `HashSet` with [`IntHasher`].
pub type IntHashSet<K> = HashSet<K, BuildHasherDefault<IntHasher>>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn voxel_keys_spread_over_buckets_and_round_trip() {
        // a 40^3 block of neighbouring voxel keys: every key found again, and the low bits
        // (hashbrown's bucket index) of the hashes not piled up in a few buckets
        let mut m: IntHashMap<(i64, i64, i64), usize> = IntHashMap::default();
        let mut low = vec![0usize; 1024];
        for x in -20..20i64 {
            for y in -20..20i64 {
                for z in -20..20i64 {
                    let k = (x, y, z);
                    let n = m.len();
                    m.insert(k, n);
                    let mut h = IntHasher::default();
                    std::hash::Hash::hash(&k, &mut h);
                    low[(h.finish() & 1023) as usize] += 1;
                }
            }
        }
        assert_eq!(m.len(), 64_000);
        // insertion index of (x, y, z) = ((x + 20) * 40 + (y + 20)) * 40 + (z + 20)
        assert_eq!(m[&(-20, 5, 19)], 25 * 40 + 39);
        // 64000 keys in 1024 buckets: 62.5 on average; a poor hash would leave most empty
        let max = *low.iter().max().unwrap_or(&0);
        let empty = low.iter().filter(|&&c| c == 0).count();
        assert!(max < 200 && empty < 10, "max bucket {max}, empty {empty}");
    }
}
