//! Stable content hashes that name caches and finished cells (FNV-1a 64, as hex).

/// FNV-1a 64 of a string, as 16 hex digits.
pub fn fnv(s: &str) -> String {
    fnv_bytes(s.bytes())
}

/// FNV-1a 64 of bytes, as 16 hex digits.
pub fn fnv_bytes(bytes: impl IntoIterator<Item = u8>) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}
