//! SHA-256 digests of escalation masks and of raw bytes.

use sha2::{Digest, Sha256};

pub fn sha256_hex(bytes: &[u8]) -> String {
    hex(Sha256::digest(bytes).as_slice())
}

fn hex(digest: &[u8]) -> String {
    digest.iter().map(|b| format!("{b:02x}")).collect()
}

/// SHA-256 hex of `mask.astype(np.uint8).tobytes()` for a C-ordered mask, hashed a block at a
/// time so that no buffer grows with the mask.
pub fn mask_digest(mask: &[bool]) -> String {
    let mut hasher = Sha256::new();
    let mut block = [0u8; 4096];
    for part in mask.chunks(block.len()) {
        for (byte, &m) in block.iter_mut().zip(part) {
            *byte = u8::from(m);
        }
        hasher.update(&block[..part.len()]);
    }
    hex(hasher.finalize().as_slice())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_digest_is_sha256_of_nothing() {
        assert_eq!(mask_digest(&[]), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
    }

    #[test]
    fn blocks_hash_as_one_byte_string() {
        let mask: Vec<bool> = (0..10_000u32).map(|i| i.count_ones() % 3 == 0).collect();
        let bytes: Vec<u8> = mask.iter().map(|&m| u8::from(m)).collect();
        assert_eq!(mask_digest(&mask), sha256_hex(&bytes));
    }
}
