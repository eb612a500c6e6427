//! SHA-256 digests of escalation masks and of raw bytes.

use sha2::{Digest, Sha256};

pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// SHA-256 hex of `mask.astype(np.uint8).tobytes()` for a C-ordered mask.
pub fn mask_digest(mask: &[bool]) -> String {
    let bytes: Vec<u8> = mask.iter().map(|&m| u8::from(m)).collect();
    sha256_hex(&bytes)
}

#[cfg(test)]
mod tests {
    #[test]
    fn empty_digest_is_sha256_of_nothing() {
        assert_eq!(super::mask_digest(&[]), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
    }
}
