//! Checksums inside JSON metadata files.
//!
//! A sealed file is a JSON object whose last key is `"checksum": "sha256:<64 hex>"`: the
//! SHA-256 of the file's exact bytes with those 64 digits replaced by zeros. Every field is
//! covered, the file stays plain JSON for any reader (pandas, jq), and verifying it needs no
//! re-serialisation (numbers are hashed as written).

use sha2::{Digest, Sha256};

const MARK: &[u8] = b"\"checksum\": \"sha256:";
const TAIL: &[u8] = b"\"\n}\n";
const DIGITS: usize = 64;

/// What is wrong with a sealed file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum SealError {
    /// It has no checksum (written before checksums, or cut short).
    Unsealed,
    /// Its bytes do not hash to its checksum.
    Mismatch,
}

impl std::fmt::Display for SealError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            SealError::Unsealed => "it has no checksum (cut short, or written without one)",
            SealError::Mismatch => "its checksum does not match its contents",
        })
    }
}

fn digest_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// Seals a JSON object (as serialised, pretty or compact): appends the checksum key.
pub fn seal(json: &[u8]) -> Vec<u8> {
    let mut end = json.len();
    while end > 0 && json[end - 1].is_ascii_whitespace() {
        end -= 1;
    }
    assert!(
        end > 0 && json[end - 1] == b'}',
        "a sealed file is an object"
    );
    let mut body = json[..end - 1].to_vec();
    while body.last().is_some_and(|b| b.is_ascii_whitespace()) {
        body.pop();
    }
    let empty = body.last() == Some(&b'{');
    if !empty {
        body.push(b',');
    }
    body.extend_from_slice(b"\n  ");
    body.extend_from_slice(MARK);
    let at = body.len();
    body.extend(std::iter::repeat_n(b'0', DIGITS));
    body.extend_from_slice(TAIL);
    let h = digest_hex(&body);
    body[at..at + DIGITS].copy_from_slice(h.as_bytes());
    body
}

/// Checks a sealed file; returns its bytes (still valid JSON: readers ignore the extra key).
pub fn unseal(bytes: &[u8]) -> Result<&[u8], SealError> {
    let n = bytes.len();
    let need = MARK.len() + DIGITS + TAIL.len();
    if n < need || !bytes.ends_with(TAIL) {
        return Err(SealError::Unsealed);
    }
    let at = n - TAIL.len() - DIGITS;
    if &bytes[at - MARK.len()..at] != MARK {
        return Err(SealError::Unsealed);
    }
    let mut zeroed = bytes.to_vec();
    zeroed[at..at + DIGITS].fill(b'0');
    if digest_hex(&zeroed).as_bytes() == &bytes[at..at + DIGITS] {
        Ok(bytes)
    } else {
        Err(SealError::Mismatch)
    }
}

/// A sealed value serialised pretty.
pub fn seal_json<T: serde::Serialize>(v: &T) -> Vec<u8> {
    seal(&serde_json::to_vec_pretty(v).expect("metadata serialises"))
}

/// A sealed value serialised on one line (embedded in Parquet key-value metadata).
pub fn seal_json_compact<T: serde::Serialize>(v: &T) -> Vec<u8> {
    seal(&serde_json::to_vec(v).expect("metadata serialises"))
}

/// Decodes a sealed file into `T`; the error says what is wrong.
pub fn open_json<T: serde::de::DeserializeOwned>(bytes: &[u8]) -> Result<T, String> {
    let b = unseal(bytes).map_err(|e| e.to_string())?;
    serde_json::from_slice(b).map_err(|e| format!("it does not decode ({e})"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_single_bit_flip_is_found() {
        let v = serde_json::json!({"stem": "000001-0123456789ab", "rows": {"steps": 12}, "x": 0.1});
        for s in [seal_json(&v), seal_json_compact(&v), seal(b"{}")] {
            assert!(unseal(&s).is_ok());
            let back: serde_json::Value = serde_json::from_slice(unseal(&s).unwrap()).unwrap();
            assert!(back.get("checksum").is_some());
            for i in 0..s.len() {
                for bit in 0..8 {
                    let mut d = s.clone();
                    d[i] ^= 1 << bit;
                    assert!(unseal(&d).is_err(), "flip of bit {bit} of byte {i}");
                }
            }
            for cut in 0..s.len() {
                assert!(unseal(&s[..cut]).is_err(), "cut at {cut}");
            }
        }
    }

    #[test]
    fn fields_are_read_back() {
        #[derive(serde::Serialize, serde::Deserialize, PartialEq, Debug)]
        struct R {
            a: u64,
            b: String,
        }
        let r = R {
            a: 7,
            b: "x".into(),
        };
        assert_eq!(open_json::<R>(&seal_json(&r)).unwrap(), r);
        assert!(open_json::<R>(b"{\"a\": 7, \"b\": \"x\"}").is_err());
    }
}
