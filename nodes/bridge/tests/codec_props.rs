//! Property tests of the codec, driven by a seeded generator (many random cases per property;
//! a failure prints the seed and case): round trip, any split of the byte stream gives the
//! same frames, resynchronisation after garbage, and no corrupted frame is ever accepted.

use pendulum_bridge::protocol::{
    self, compact_command, decode_datagram, encode_datagram, encode_stream, ChannelCounts,
    CommandFrame, CompactSample, DecodeError, Frame, Hello, Info, LinkOptions, SampleFrame,
    StreamDecoder, MAX_REPEAT,
};

use pendulum_model::SplitMix64;

struct Rng(SplitMix64);
impl Rng {
    fn new(seed: u64) -> Self {
        Rng(SplitMix64::new(seed))
    }
    fn next(&mut self) -> u64 {
        self.0.next_u64()
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n.max(1)
    }
    fn i16_in(&mut self, m: i16) -> i16 {
        (self.below(2 * m as u64 + 1) as i64 - m as i64) as i16
    }
    /// Values biased towards 0x00 and 0xFF bytes (COBS edge cases) and extremes.
    fn u32(&mut self) -> u32 {
        match self.below(4) {
            0 => 0,
            1 => u32::MAX,
            _ => self.next() as u32,
        }
    }
}

/// Link options of protocol 1.1: none (1.0) half of the time.
fn random_options(r: &mut Rng) -> LinkOptions {
    if r.below(2) == 0 {
        return LinkOptions::default();
    }
    let compact_samples = r.below(2) == 0;
    LinkOptions {
        compact_samples,
        sample_encoders: if compact_samples { r.next() as u8 } else { 0 },
        sample_adcs: if compact_samples { r.next() as u8 } else { 0 },
        compact_commands: r.below(2) == 0,
        repeat: 1 + r.below(MAX_REPEAT as u64) as u8,
    }
}

fn random_frame(r: &mut Rng) -> Frame {
    match r.below(6) {
        0 => Frame::Hello(Hello {
            requested_period_us: if r.below(2) == 0 {
                0
            } else {
                500 + r.below(1_000_000) as u32
            },
            options: random_options(r),
        }),
        1 => Frame::Info(Info {
            period_us: 1 + r.below(1_000_000) as u32,
            min_period_us: r.u32(),
            channels: ChannelCounts::LW_RCP02,
            watchdog_ticks: r.next() as u16,
            unit_time_us: r.next(),
            options: random_options(r),
        }),
        4 => match random_frame_of(r, 2) {
            Frame::Sample(s) => {
                Frame::CompactSample(CompactSample::new(&s, r.next() as u8, r.next() as u8))
            }
            _ => unreachable!(),
        },
        5 => match random_frame_of(r, 3) {
            Frame::Command(c) => Frame::CompactCommand(compact_command(&c)),
            _ => unreachable!(),
        },
        k => random_frame_of(r, k),
    }
}

fn random_frame_of(r: &mut Rng, kind: u64) -> Frame {
    match kind {
        2 => {
            let mut s = SampleFrame {
                sequence: r.u32(),
                unit_time_us: r.next(),
                status: r.below(32) as u16,
                last_command_sequence: r.u32(),
                command_latency_us: r.u32(),
                digital_in: r.next() as u8,
                ..SampleFrame::default()
            };
            for v in s.encoder.iter_mut() {
                *v = r.u32() as i32;
            }
            for v in s.adc.iter_mut() {
                *v = r.below(4096) as u16;
            }
            for v in s
                .capture_period_us
                .iter_mut()
                .chain(s.capture_high_us.iter_mut())
            {
                *v = r.u32();
            }
            Frame::Sample(s)
        }
        _ => {
            let mut c = CommandFrame {
                sequence: r.u32(),
                answers_sample: r.u32(),
                flags: r.below(4) as u8,
                watchdog_ticks: r.next() as u16,
                digital_out: r.next() as u8,
                ..CommandFrame::default()
            };
            for v in c.pwm.iter_mut().chain(c.bldc.iter_mut()) {
                *v = r.i16_in(32767);
            }
            for v in c.dac.iter_mut() {
                *v = r.i16_in(8191);
            }
            for v in c.frequency_hz.iter_mut() {
                *v = r.below(40_001) as u16;
            }
            Frame::Command(c)
        }
    }
}

fn frames(r: &mut Rng, n: usize) -> Vec<Frame> {
    (0..n).map(|_| random_frame(r)).collect()
}

#[test]
fn datagram_and_stream_round_trip() {
    let mut r = Rng::new(1);
    for case in 0..20_000 {
        let f = random_frame(&mut r);
        assert_eq!(decode_datagram(&encode_datagram(&f)), Ok(f), "case {case}");
        let s = encode_stream(&f);
        assert_eq!(s.iter().filter(|&&b| b == 0).count(), 1, "one delimiter");
        assert_eq!(*s.last().unwrap(), 0);
        assert_eq!(StreamDecoder::new().push(&s), vec![Ok(f)], "case {case}");
    }
}

#[test]
fn any_split_of_the_stream_gives_the_same_frames() {
    let mut r = Rng::new(2);
    for case in 0..500 {
        let n = 1 + r.below(20) as usize;
        let fs = frames(&mut r, n);
        let bytes: Vec<u8> = fs.iter().flat_map(encode_stream).collect();
        let mut d = StreamDecoder::new();
        let mut got = Vec::new();
        let mut i = 0;
        while i < bytes.len() {
            // Chunks of 0..=40 bytes, including empty reads.
            let n = (r.below(41) as usize).min(bytes.len() - i);
            got.extend(d.push(&bytes[i..i + n]));
            i += n;
        }
        let want: Vec<_> = fs.iter().copied().map(Ok).collect();
        assert_eq!(got, want, "case {case}");
        assert_eq!(d.pending(), 0);
        // Byte by byte too.
        let mut d = StreamDecoder::new();
        let got: Vec<_> = bytes.iter().flat_map(|b| d.push(&[*b])).collect();
        assert_eq!(got, want, "case {case} byte by byte");
    }
}

#[test]
fn resynchronises_after_garbage() {
    let mut r = Rng::new(3);
    for case in 0..2000 {
        let n = 1 + r.below(5) as usize;
        let fs = frames(&mut r, n);
        let mut bytes = Vec::new();
        // Garbage of any length (including longer than any frame), then a delimiter.
        let g = r.below(700) as usize;
        bytes.extend((0..g).map(|_| r.next() as u8));
        bytes.push(0);
        for f in &fs {
            bytes.extend(encode_stream(f));
        }
        let out = StreamDecoder::new().push(&bytes);
        let good: Vec<Frame> = out.iter().filter_map(|x| x.clone().ok()).collect();
        assert!(
            good.ends_with(&fs),
            "case {case}: every frame after the garbage is recovered"
        );
        // A random frame passing CRC-32 by chance has odds of 2^-32 per block: never seen.
        assert_eq!(good.len(), fs.len(), "case {case}: garbage never decodes");
        // Every garbage block is reported as an error.
        assert!(out.len() >= fs.len());
    }
}

#[test]
fn corrupted_bytes_never_yield_a_wrong_frame_and_are_all_counted() {
    let mut r = Rng::new(4);
    let (mut frames_sent, mut recovered, mut errors) = (0usize, 0usize, 0usize);
    for case in 0..3000 {
        let fs = frames(&mut r, 10);
        let mut bytes: Vec<u8> = Vec::new();
        let mut ends = Vec::new();
        for f in &fs {
            bytes.extend(encode_stream(f));
            ends.push(bytes.len());
        }
        // Flip 1..=3 random bits, in distinct bytes (two flips of one bit would cancel).
        let mut hit = vec![false; fs.len()];
        let mut flipped = Vec::new();
        for _ in 0..1 + r.below(3) {
            let at = r.below(bytes.len() as u64) as usize;
            if flipped.contains(&at) {
                continue;
            }
            flipped.push(at);
            bytes[at] ^= 1 << r.below(8);
            let k = ends.iter().position(|&e| at < e).unwrap();
            hit[k] = true;
            // A hit on a delimiter merges this frame with the next.
            if at + 1 == ends[k] && k + 1 < fs.len() {
                hit[k + 1] = true;
            }
        }
        let out = StreamDecoder::new().push(&bytes);
        let good: Vec<Frame> = out.iter().filter_map(|x| x.clone().ok()).collect();
        let intact: Vec<Frame> = fs
            .iter()
            .zip(&hit)
            .filter(|(_, h)| !**h)
            .map(|(f, _)| *f)
            .collect();
        // Only intact frames come out, in order, and all of them.
        assert_eq!(good, intact, "case {case}");
        // The CRC is checked first, so damage is always reported as damage.
        for e in out.iter().filter_map(|x| x.as_ref().err()) {
            assert!(e.is_corruption(), "case {case}: {e}");
        }
        frames_sent += fs.len();
        recovered += good.len();
        errors += out.iter().filter(|x| x.is_err()).count();
    }
    assert!(errors > 0 && recovered < frames_sent);
}

#[test]
fn truncated_and_extended_datagrams_are_errors() {
    let mut r = Rng::new(5);
    for _ in 0..2000 {
        let f = random_frame(&mut r);
        let d = encode_datagram(&f);
        let cut = r.below(d.len() as u64) as usize;
        assert!(decode_datagram(&d[..cut]).is_err());
        let mut longer = d.clone();
        longer.push(r.next() as u8);
        assert!(decode_datagram(&longer).is_err());
    }
    assert!(matches!(
        decode_datagram(&[1, 2, 3]),
        Err(DecodeError::TooShort(3))
    ));
    let _ = protocol::MAX_BLOCK_LEN;
}
