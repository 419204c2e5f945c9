//! Replays the committed fuzz corpus (`fuzz/corpus/decode/`, seeds and inputs the fuzzer
//! found interesting) through the fuzz target's check, so that CI runs it as a regression
//! test without the fuzzer.

use std::path::Path;

#[test]
fn fuzz_corpus_replays_without_panic() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus/decode");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
        let p = e.unwrap().path();
        let data = std::fs::read(&p).unwrap();
        let r = std::panic::catch_unwind(|| pendulum_bridge::protocol::fuzz_check(&data));
        assert!(r.is_ok(), "corpus input {} panics", p.display());
        n += 1;
    }
    assert!(n >= 20, "corpus has only {n} inputs");
}

/// The protocol 1.1 seeds were written by an independent encoder (Python, from the layout
/// tables of `docs/lw-rcp02-protocol.md`): the codec must read them as those tables say.
#[test]
fn protocol_1_1_seeds_decode_as_documented() {
    use pendulum_bridge::protocol::{decode_datagram, DecodeError, Frame, StreamDecoder};
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus/decode");
    let read = |n: &str| std::fs::read(dir.join(n)).unwrap();
    let Ok(Frame::Hello(h)) = decode_datagram(&read("dgram_hello_options")) else {
        panic!("hello")
    };
    assert_eq!(h.requested_period_us, 1000);
    let o = h.options;
    assert!(o.compact_samples && o.compact_commands);
    assert_eq!(
        (o.sample_encoders, o.sample_adcs, o.repeat),
        (0x0F, 0xC0, 2)
    );
    let Ok(Frame::Info(i)) = decode_datagram(&read("dgram_info_options")) else {
        panic!("info")
    };
    assert_eq!(
        (i.period_us, i.watchdog_ticks, i.unit_time_us),
        (1000, 3, 123456)
    );
    assert_eq!(i.options, o);
    let Ok(Frame::CompactSample(c)) = decode_datagram(&read("dgram_compact_sample")) else {
        panic!("compact sample")
    };
    let s = c.sample;
    assert_eq!((s.sequence, s.unit_time_us, s.status), (42, 42000, 8));
    assert_eq!((s.last_command_sequence, s.command_latency_us), (41, 310));
    assert_eq!(s.encoder, [1, -2, 30000, -40000, 0, 0, 0, 0]);
    assert_eq!(s.adc, [0, 0, 0, 0, 0, 0, 2048, 4095]);
    let Ok(Frame::CompactCommand(k)) = decode_datagram(&read("dgram_compact_command")) else {
        panic!("compact command")
    };
    assert_eq!(
        (k.sequence, k.answers_sample, k.flags, k.watchdog_ticks),
        (43, 42, 1, 3)
    );
    assert_eq!(k.bldc, [-32767, 0]);
    assert!(matches!(
        decode_datagram(&read("dgram_compact_bad_mask")),
        Err(DecodeError::Length { .. })
    ));
    assert!(matches!(
        decode_datagram(&read("dgram_hello_bad_repeat")),
        Err(DecodeError::Field { .. })
    ));
    let r = StreamDecoder::new().push(&read("stream_compact_link"));
    assert_eq!(r.len(), 7);
    assert!(r[..6].iter().all(|x| x.is_ok()) && r[6].is_err(), "{r:?}");
}
