//! Consistent Overhead Byte Stuffing (Cheshire & Baker 1999): the byte-stream framing of the
//! protocol. An encoded frame contains no `0x00`; frames on a stream are separated by one
//! `0x00`. Overhead: one byte per 254 bytes of data, plus the code byte (+1 for frames < 254).

/// Why a COBS block does not decode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum CobsError {
    /// A `0x00` inside the block (the stream splitter never passes one; a caller did).
    #[error("COBS: zero byte at offset {0} inside a block")]
    ZeroInBlock(usize),
    /// A code byte points past the end of the block.
    #[error("COBS: code byte at offset {at} runs {over} byte(s) past the end of the block")]
    Truncated {
        /// Offset of the code byte.
        at: usize,
        /// How far past the end it points.
        over: usize,
    },
}

/// Appends the COBS encoding of `data` to `out` (no delimiter).
pub fn encode_into(data: &[u8], out: &mut Vec<u8>) {
    let mut code_at = out.len();
    out.push(0); // placeholder for the first code byte
    let mut code: u8 = 1;
    for &b in data {
        if b == 0 {
            out[code_at] = code;
            code_at = out.len();
            out.push(0);
            code = 1;
        } else {
            out.push(b);
            code += 1;
            if code == 0xFF {
                out[code_at] = code;
                code_at = out.len();
                out.push(0);
                code = 1;
            }
        }
    }
    out[code_at] = code;
}

/// Decodes one COBS block (without its delimiter) into `out` (cleared first).
pub fn decode_into(block: &[u8], out: &mut Vec<u8>) -> Result<(), CobsError> {
    out.clear();
    let mut i = 0;
    while i < block.len() {
        let code = block[i];
        if code == 0 {
            return Err(CobsError::ZeroInBlock(i));
        }
        let end = i + code as usize;
        if end > block.len() {
            return Err(CobsError::Truncated {
                at: i,
                over: end - block.len(),
            });
        }
        for (j, &b) in block[i + 1..end].iter().enumerate() {
            if b == 0 {
                return Err(CobsError::ZeroInBlock(i + 1 + j));
            }
            out.push(b);
        }
        i = end;
        // A code of 0xFF means 254 data bytes and no implied zero; otherwise a zero follows,
        // except at the very end of the block.
        if code != 0xFF && i < block.len() {
            out.push(0);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn enc(d: &[u8]) -> Vec<u8> {
        let mut v = Vec::new();
        encode_into(d, &mut v);
        v
    }

    #[test]
    fn known_vectors_from_the_paper() {
        // Vectors from the COBS paper / Wikipedia.
        assert_eq!(enc(&[]), [0x01]);
        assert_eq!(enc(&[0x00]), [0x01, 0x01]);
        assert_eq!(enc(&[0x00, 0x00]), [0x01, 0x01, 0x01]);
        assert_eq!(
            enc(&[0x11, 0x22, 0x00, 0x33]),
            [0x03, 0x11, 0x22, 0x02, 0x33]
        );
        assert_eq!(
            enc(&[0x11, 0x00, 0x00, 0x00]),
            [0x02, 0x11, 0x01, 0x01, 0x01]
        );
        let ramp: Vec<u8> = (1..=254).collect();
        let e = enc(&ramp);
        assert_eq!(e.len(), 256);
        assert_eq!(e[0], 0xFF);
        assert_eq!(e[255], 0x01);
    }

    #[test]
    fn round_trips_all_lengths_and_zero_patterns() {
        let mut out = Vec::new();
        for len in 0..600usize {
            for pattern in 0..4u8 {
                let d: Vec<u8> = (0..len)
                    .map(|i| match pattern {
                        0 => 0,
                        1 => (i % 251) as u8 + 1,
                        2 => (i * 7 % 256) as u8,
                        _ => {
                            if i % 300 == 299 {
                                0
                            } else {
                                0xAB
                            }
                        }
                    })
                    .collect();
                let e = enc(&d);
                assert!(!e.contains(&0), "len {len} pattern {pattern}");
                assert!(e.len() <= d.len() + 1 + d.len() / 254 + 1);
                decode_into(&e, &mut out).unwrap();
                assert_eq!(out, d, "len {len} pattern {pattern}");
            }
        }
    }

    #[test]
    fn bad_blocks_are_errors() {
        let mut out = Vec::new();
        assert_eq!(
            decode_into(&[0x05, 1, 2], &mut out),
            Err(CobsError::Truncated { at: 0, over: 2 })
        );
        assert_eq!(
            decode_into(&[0x02, 0], &mut out),
            Err(CobsError::ZeroInBlock(1))
        );
    }
}
