//! The LW-RCP02 wire protocol, version 1 (defined by this project; the unit's own protocol is
//! not public). The full description with byte tables is `docs/lw-rcp02-protocol.md`; this
//! module is its reference implementation, sans-io: bytes in → frames or errors out, frames in
//! → bytes out.
//!
//! ## Frame (all integers little-endian)
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 1 | protocol version, [`VERSION`] = 1 |
//! | 1 | 1 | frame type ([`FrameType`]) |
//! | 2 | 2 | body length n \[bytes\] (u16) |
//! | 4 | n | body (layout per type, fixed size in version 1) |
//! | 4+n | 4 | CRC-32 (IEEE 802.3, reflected, init/xorout `FFFFFFFF`, as zlib) of bytes 0..4+n |
//!
//! Every version keeps the version byte first and the CRC last, so a receiver can always tell
//! "corrupted" ([`DecodeError::Crc`]) from "a newer protocol" ([`DecodeError::UnsupportedVersion`]).
//!
//! * **Byte stream** (USB CDC serial, pty): each frame is COBS-encoded and followed by one
//!   `0x00` ([`encode_stream`], [`StreamDecoder`]). A receiver resynchronises at the next `0x00`.
//! * **Datagrams** (UDP): one frame per datagram, not COBS-encoded ([`encode_datagram`],
//!   [`decode_datagram`]).

use crate::cobs;
use pendulum_msgs::{
    ADC_CHANNELS, BLDC_CHANNELS, CAPTURE_CHANNELS, DAC_CHANNELS, ENCODER_CHANNELS,
    FREQUENCY_CHANNELS, PWM_CHANNELS,
};

/// The protocol version this crate speaks.
pub const VERSION: u8 = 1;
/// Header bytes before the body.
pub const HEADER_LEN: usize = 4;
/// CRC bytes after the body.
pub const CRC_LEN: usize = 4;
/// Largest frame of version 1 \[bytes\] (a sample: 4 + 103 + 4); longer stream blocks are
/// discarded without decoding.
pub const MAX_FRAME_LEN: usize = 256;
/// Largest COBS block the stream decoder buffers \[bytes\].
pub const MAX_BLOCK_LEN: usize = MAX_FRAME_LEN + MAX_FRAME_LEN / 254 + 2;
/// Full scale of a signed duty (PWM, BLDC) on the wire: duty = code / 32767, code in ±32767.
pub const DUTY_FULL_SCALE: i16 = 32767;
/// Full scale of a 14-bit DAC code: volts = code · 10 / 8191, code in ±8191.
pub const DAC_FULL_SCALE: i16 = 8191;
/// DAC output at full scale \[V\].
pub const DAC_FULL_SCALE_V: f32 = 10.0;
/// Largest 12-bit ADC code.
pub const ADC_MAX: u16 = 4095;
/// Largest frequency output \[Hz\].
pub const FREQUENCY_MAX_HZ: u16 = 40_000;
/// Shortest sample period the unit supports \[µs\] (2 kHz).
pub const MIN_PERIOD_US: u32 = 500;

/// Frame types.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum FrameType {
    /// Host → unit: start (or restart) a session, optionally asking for a sample period.
    Hello = 0x01,
    /// Unit → host: the answer to [`FrameType::Hello`]: period, channel counts, unit time.
    Info = 0x02,
    /// Unit → host: one sample, every tick.
    Sample = 0x10,
    /// Host → unit: the outputs, one per sample.
    Command = 0x20,
    /// Unit → host (protocol 1.1, negotiated): a sample with only the channels in use.
    CompactSample = 0x11,
    /// Host → unit (protocol 1.1, negotiated): only the BLDC duties; all other outputs zero.
    CompactCommand = 0x21,
}

impl FrameType {
    fn from_u8(b: u8) -> Option<Self> {
        Some(match b {
            0x01 => FrameType::Hello,
            0x02 => FrameType::Info,
            0x10 => FrameType::Sample,
            0x20 => FrameType::Command,
            0x11 => FrameType::CompactSample,
            0x21 => FrameType::CompactCommand,
            _ => return None,
        })
    }

    /// Body length of this type in protocol 1.0 \[bytes\]; for the types of 1.1 whose
    /// length varies, the shortest ([`Frame::body_len`] gives a frame's own).
    pub fn body_len(self) -> usize {
        match self {
            FrameType::Hello => 4,
            FrameType::Info => 29,
            FrameType::Sample => 103,
            FrameType::Command => 46,
            FrameType::CompactSample => COMPACT_SAMPLE_FIXED_LEN,
            FrameType::CompactCommand => 15,
        }
    }
}

/// Host → unit: start a session. Body (4 bytes, protocol 1.0; 8 bytes, 1.1):
/// `requested_period_us` u32 (0: keep the unit's period; otherwise ≥ [`MIN_PERIOD_US`]), then
/// in 1.1 the [`LinkOptions`] asked for (4 bytes). A HELLO without options asks for none.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Hello {
    /// Sample period asked for \[µs\], 0 = keep.
    pub requested_period_us: u32,
    /// Link options asked for (protocol 1.1; the default is 1.0's behaviour and is sent as
    /// the 4-byte body).
    pub options: LinkOptions,
}

/// Most copies of each sample and command [`LinkOptions::repeat`] may ask for.
pub const MAX_REPEAT: u8 = 3;

/// Fixed part of a COMPACT_SAMPLE body \[bytes\] (before the channel values).
pub const COMPACT_SAMPLE_FIXED_LEN: usize = 24;

/// Link options of protocol 1.1, asked for in [`Hello`] and granted in [`Info`] (4 bytes on
/// the wire):
///
/// | off | type | field |
/// |---|---|---|
/// | 0 | u8 | flags: bit 0 compact samples, bit 1 compact commands (others 0) |
/// | 1 | u8 | encoders carried by compact samples, bit i = encoder i (0 unless bit 0) |
/// | 2 | u8 | ADC channels carried by compact samples, bit i = ADC i (0 unless bit 0) |
/// | 3 | u8 | `repeat`: copies of every SAMPLE/COMMAND frame sent, 1..=[`MAX_REPEAT`] |
///
/// Each copy is a frame of its own (a datagram, or a COBS block), so that a corrupted copy
/// costs nothing while another arrives; the receiver keeps the first intact copy of a
/// sequence number and drops the others.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LinkOptions {
    /// The unit sends [`CompactSample`]s instead of 103-byte samples.
    pub compact_samples: bool,
    /// Encoders a compact sample carries (bit i = encoder i).
    pub sample_encoders: u8,
    /// ADC channels a compact sample carries (bit i = ADC i).
    pub sample_adcs: u8,
    /// The host may send COMPACT_COMMAND frames (BLDC duties only) when every other output
    /// is zero.
    pub compact_commands: bool,
    /// Copies of each sample and command, 1..=[`MAX_REPEAT`].
    pub repeat: u8,
}

impl Default for LinkOptions {
    /// Protocol 1.0: full frames, sent once.
    fn default() -> Self {
        LinkOptions {
            compact_samples: false,
            sample_encoders: 0,
            sample_adcs: 0,
            compact_commands: false,
            repeat: 1,
        }
    }
}

/// Unit → host, protocol 1.1 (when [`LinkOptions::compact_samples`] was granted): a sample
/// with only the channels in use. Body (24 + 4·e + 2·a bytes, e and a the bits set in the
/// masks):
///
/// | off | type | field |
/// |---|---|---|
/// | 0 | u32 | `sequence` (as in [`SampleFrame`]) |
/// | 4 | u64 | `unit_time_us` \[µs\] |
/// | 12 | u16 | `status` |
/// | 14 | u32 | `last_command_sequence` |
/// | 18 | u32 | `command_latency_us` \[µs\] |
/// | 22 | u8 | encoder mask, bit i = encoder i carried |
/// | 23 | u8 | ADC mask, bit i = ADC i carried |
/// | 24 | i32 × e | the carried encoder counters, ascending channel \[counts\] |
/// | 24+4e | u16 × a | the carried ADC codes, ascending channel, 0..=4095 |
///
/// Channels not carried (and the digital inputs and captures) are 0 in [`Self::sample`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CompactSample {
    /// Encoders carried (bit i = encoder i).
    pub encoders: u8,
    /// ADC channels carried (bit i = ADC i).
    pub adcs: u8,
    /// The sample; channels not carried are 0.
    pub sample: SampleFrame,
}

impl CompactSample {
    /// The compact form of `s` carrying the channels of the masks (the others set to 0).
    pub fn new(s: &SampleFrame, encoders: u8, adcs: u8) -> Self {
        let mut c = SampleFrame {
            sequence: s.sequence,
            unit_time_us: s.unit_time_us,
            status: s.status,
            last_command_sequence: s.last_command_sequence,
            command_latency_us: s.command_latency_us,
            ..SampleFrame::default()
        };
        for i in 0..ENCODER_CHANNELS {
            if encoders & (1 << i) != 0 {
                c.encoder[i] = s.encoder[i];
            }
        }
        for i in 0..ADC_CHANNELS {
            if adcs & (1 << i) != 0 {
                c.adc[i] = s.adc[i];
            }
        }
        CompactSample {
            encoders,
            adcs,
            sample: c,
        }
    }

    /// Body length \[bytes\].
    pub fn body_len(&self) -> usize {
        COMPACT_SAMPLE_FIXED_LEN
            + 4 * self.encoders.count_ones() as usize
            + 2 * self.adcs.count_ones() as usize
    }
}

/// Whether `c` can go as a COMPACT_COMMAND without loss: every output but the BLDC duties 0.
pub fn fits_compact_command(c: &CommandFrame) -> bool {
    c.pwm.iter().all(|&v| v == 0)
        && c.dac.iter().all(|&v| v == 0)
        && c.digital_out == 0
        && c.frequency_hz.iter().all(|&v| v == 0)
}

/// `c` with every output a COMPACT_COMMAND does not carry set to 0.
pub fn compact_command(c: &CommandFrame) -> CommandFrame {
    CommandFrame {
        sequence: c.sequence,
        answers_sample: c.answers_sample,
        flags: c.flags,
        watchdog_ticks: c.watchdog_ticks,
        bldc: c.bldc,
        ..CommandFrame::default()
    }
}

/// Unit → host: the unit's description. Body (29 bytes):
///
/// | off | type | field |
/// |---|---|---|
/// | 0 | u32 | `period_us`: the sample period now in force \[µs\] |
/// | 4 | u32 | `min_period_us`: the shortest period supported \[µs\] |
/// | 8 | u8 ×11 | channel counts: encoders, ADCs, ADC bits, digital-in bits, captures, PWMs, BLDCs, DACs, DAC bits, digital-out bits, frequency outputs |
/// | 19 | u16 | `watchdog_ticks`: the watchdog the unit uses until a command sets one |
/// | 21 | u64 | `unit_time_us`: the unit clock when the INFO frame was sent \[µs\] |
/// | 29 | 4 bytes | protocol 1.1, only in answer to a HELLO with options: the [`LinkOptions`] granted |
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Info {
    /// Sample period in force \[µs\].
    pub period_us: u32,
    /// Shortest period the unit supports \[µs\].
    pub min_period_us: u32,
    /// Channel counts.
    pub channels: ChannelCounts,
    /// Default watchdog \[ticks\] (0 = off).
    pub watchdog_ticks: u16,
    /// Unit clock at sending \[µs\].
    pub unit_time_us: u64,
    /// Link options granted (protocol 1.1; the default: none, sent as the 29-byte body).
    pub options: LinkOptions,
}

/// Channel counts and resolutions the unit reports in [`Info`] (paper 1, Table 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChannelCounts {
    /// 32-bit encoder counters.
    pub encoders: u8,
    /// ADC channels.
    pub adcs: u8,
    /// ADC resolution \[bits\].
    pub adc_bits: u8,
    /// Digital inputs \[bits\].
    pub digital_in: u8,
    /// Period/duty capture channels.
    pub captures: u8,
    /// PWM outputs.
    pub pwms: u8,
    /// BLDC PWM outputs.
    pub bldcs: u8,
    /// DAC outputs.
    pub dacs: u8,
    /// DAC resolution \[bits\].
    pub dac_bits: u8,
    /// Digital outputs \[bits\].
    pub digital_out: u8,
    /// Frequency outputs.
    pub frequencies: u8,
}

impl ChannelCounts {
    /// The LW-RCP02's I/O (paper 1, Table 1), which version 1 frames carry.
    pub const LW_RCP02: ChannelCounts = ChannelCounts {
        encoders: ENCODER_CHANNELS as u8,
        adcs: ADC_CHANNELS as u8,
        adc_bits: 12,
        digital_in: 8,
        captures: CAPTURE_CHANNELS as u8,
        pwms: PWM_CHANNELS as u8,
        bldcs: BLDC_CHANNELS as u8,
        dacs: DAC_CHANNELS as u8,
        dac_bits: 14,
        digital_out: 8,
        frequencies: FREQUENCY_CHANNELS as u8,
    };
}

/// Unit → host, one per tick. Body (103 bytes):
///
/// | off | type | field |
/// |---|---|---|
/// | 0 | u32 | `sequence`: +1 per tick, wraps; 1 is the first sample of a session |
/// | 4 | u64 | `unit_time_us`: sampling instant on the unit clock \[µs\] |
/// | 12 | u16 | `status`: [`status`] bits |
/// | 14 | u32 | `last_command_sequence`: the command applied at this tick (0: none yet) |
/// | 18 | u32 | `command_latency_us`: for the last command received, its arrival minus the sampling instant of the sample it answers, on the unit clock \[µs\]; `u32::MAX` = none yet or unknown sample |
/// | 22 | i32 ×8 | encoder counters \[counts\] |
/// | 54 | u16 ×8 | ADC codes, 0..=4095 |
/// | 70 | u8 | digital inputs, bit i = input i |
/// | 71 | u32 ×4 | capture: period \[µs\], 0 = no signal |
/// | 87 | u32 ×4 | capture: high time \[µs\] |
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SampleFrame {
    /// Sample counter.
    pub sequence: u32,
    /// Sampling instant \[µs\], unit clock.
    pub unit_time_us: u64,
    /// [`status`] bits.
    pub status: u16,
    /// Sequence of the command applied at this tick.
    pub last_command_sequence: u32,
    /// Unit-measured sample → command time of the last command received \[µs\].
    pub command_latency_us: u32,
    /// Encoder counts.
    pub encoder: [i32; ENCODER_CHANNELS],
    /// 12-bit ADC codes.
    pub adc: [u16; ADC_CHANNELS],
    /// Digital inputs.
    pub digital_in: u8,
    /// Capture periods \[µs\].
    pub capture_period_us: [u32; CAPTURE_CHANNELS],
    /// Capture high times \[µs\].
    pub capture_high_us: [u32; CAPTURE_CHANNELS],
}

/// Status bits of a [`SampleFrame`]; the same values as `RcpSample.STATUS_*`.
pub mod status {
    /// Watchdog tripped: outputs forced to zero and latched until `CLEAR_WATCHDOG`.
    pub const WATCHDOG_TRIPPED: u16 = 1;
    /// The unit missed a tick deadline.
    pub const OVERRUN: u16 = 2;
    /// No command answered the previous sample before this tick; the last one stayed applied.
    pub const LATE_COMMAND: u16 = 4;
    /// Outputs enabled.
    pub const ARMED: u16 = 8;
    /// The last command frame received was rejected (CRC, layout, range).
    pub const BAD_COMMAND: u16 = 16;
    /// All bits defined in version 1.
    pub const ALL: u16 = 31;
}

/// Host → unit, one per sample. Body (46 bytes):
///
/// | off | type | field |
/// |---|---|---|
/// | 0 | u32 | `sequence`: +1 per command |
/// | 4 | u32 | `answers_sample`: the sample sequence this command answers |
/// | 8 | u8 | `flags`: bit 0 ARM, bit 1 CLEAR_WATCHDOG, others 0 |
/// | 9 | u16 | `watchdog_ticks`: ticks without a valid command before the unit trips (0 = off) |
/// | 11 | i16 ×7 | PWM duties, code/32767, ±32767 |
/// | 25 | i16 ×2 | BLDC duties (sign = direction), code/32767, ±32767 |
/// | 29 | i16 ×4 | DAC codes, ±8191 ↔ ±10 V |
/// | 37 | u8 | digital outputs, bit i = output i |
/// | 38 | u16 ×4 | frequency outputs \[Hz\], 0..=40000, 0 = off |
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CommandFrame {
    /// Command counter.
    pub sequence: u32,
    /// The sample answered.
    pub answers_sample: u32,
    /// [`flags`] bits.
    pub flags: u8,
    /// Watchdog \[ticks\], 0 = off.
    pub watchdog_ticks: u16,
    /// PWM duty codes.
    pub pwm: [i16; PWM_CHANNELS],
    /// BLDC duty codes.
    pub bldc: [i16; BLDC_CHANNELS],
    /// DAC codes.
    pub dac: [i16; DAC_CHANNELS],
    /// Digital outputs.
    pub digital_out: u8,
    /// Frequencies \[Hz\].
    pub frequency_hz: [u16; FREQUENCY_CHANNELS],
}

/// Command flag bits; the same values as `RcpCommand.FLAG_*`.
pub mod flags {
    /// Enable the outputs.
    pub const ARM: u8 = 1;
    /// Clear a latched watchdog trip.
    pub const CLEAR_WATCHDOG: u8 = 2;
    /// All bits defined in version 1.
    pub const ALL: u8 = 3;
}

/// Signed duty −1..=1 → wire code (rounded; clamped to ±32767). NaN gives `None`.
pub fn duty_to_code(d: f32) -> Option<i16> {
    if !d.is_finite() || d.abs() > 1.0 {
        return None;
    }
    Some((d * DUTY_FULL_SCALE as f32).round() as i16)
}

/// Wire code → signed duty.
pub fn code_to_duty(c: i16) -> f32 {
    c as f32 / DUTY_FULL_SCALE as f32
}

/// DAC volts (±10) → 14-bit code; `None` if not finite or out of range.
pub fn volts_to_dac_code(v: f32) -> Option<i16> {
    if !v.is_finite() || v.abs() > DAC_FULL_SCALE_V {
        return None;
    }
    Some((v / DAC_FULL_SCALE_V * DAC_FULL_SCALE as f32).round() as i16)
}

/// 14-bit DAC code → volts.
pub fn dac_code_to_volts(c: i16) -> f32 {
    c as f32 * DAC_FULL_SCALE_V / DAC_FULL_SCALE as f32
}

/// Any protocol frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Frame {
    /// See [`Hello`].
    Hello(Hello),
    /// See [`Info`].
    Info(Info),
    /// See [`SampleFrame`].
    Sample(SampleFrame),
    /// See [`CommandFrame`].
    Command(CommandFrame),
    /// See [`CompactSample`] (protocol 1.1).
    CompactSample(CompactSample),
    /// A COMPACT_COMMAND (protocol 1.1). Body (15 bytes): `sequence` u32, `answers_sample`
    /// u32, `flags` u8, `watchdog_ticks` u16, BLDC duty codes i16 ×2 (as in [`CommandFrame`]);
    /// every other output is 0 (decoded as 0; not sent).
    CompactCommand(CommandFrame),
}

impl Frame {
    /// Its type.
    pub fn frame_type(&self) -> FrameType {
        match self {
            Frame::Hello(_) => FrameType::Hello,
            Frame::Info(_) => FrameType::Info,
            Frame::Sample(_) => FrameType::Sample,
            Frame::Command(_) => FrameType::Command,
            Frame::CompactSample(_) => FrameType::CompactSample,
            Frame::CompactCommand(_) => FrameType::CompactCommand,
        }
    }

    /// Body length of this frame \[bytes\].
    pub fn body_len(&self) -> usize {
        match self {
            Frame::Hello(h) if h.options != LinkOptions::default() => 8,
            Frame::Info(i) if i.options != LinkOptions::default() => 33,
            Frame::CompactSample(c) => c.body_len(),
            f => f.frame_type().body_len(),
        }
    }

    /// The sample of a SAMPLE or COMPACT_SAMPLE frame.
    pub fn sample(&self) -> Option<&SampleFrame> {
        match self {
            Frame::Sample(s) => Some(s),
            Frame::CompactSample(c) => Some(&c.sample),
            _ => None,
        }
    }

    /// The command of a COMMAND or COMPACT_COMMAND frame.
    pub fn command(&self) -> Option<&CommandFrame> {
        match self {
            Frame::Command(c) | Frame::CompactCommand(c) => Some(c),
            _ => None,
        }
    }
}

/// Why bytes are not a valid frame. Every variant says what was wrong; none panics.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// The stream block is not valid COBS.
    #[error("{0}")]
    Cobs(#[from] cobs::CobsError),
    /// Fewer bytes than header + CRC.
    #[error("frame of {0} bytes is shorter than header + CRC ({min} bytes)", min = HEADER_LEN + CRC_LEN)]
    TooShort(usize),
    /// A stream block longer than any frame (garbage, or a lost delimiter).
    #[error("block of {0} bytes is longer than the largest frame ({MAX_FRAME_LEN} bytes)")]
    Oversize(usize),
    /// The CRC does not match: the frame was corrupted.
    #[error("CRC mismatch: frame says {stated:08x}, bytes give {computed:08x}")]
    Crc {
        /// CRC in the trailer.
        stated: u32,
        /// CRC of the bytes.
        computed: u32,
    },
    /// An intact frame of another protocol version.
    #[error("frame of LW-RCP02 protocol version {got}; this side speaks version {VERSION} only (update the bridge or the unit firmware)")]
    UnsupportedVersion {
        /// Version byte of the frame.
        got: u8,
    },
    /// An intact version-1 frame of a type version 1 does not define.
    #[error("unknown frame type 0x{0:02x}")]
    UnknownType(u8),
    /// Body length does not match the header or the type.
    #[error("{ty:?} frame: body of {got} bytes, expected {expected}")]
    Length {
        /// The frame type.
        ty: FrameType,
        /// Required.
        expected: usize,
        /// Found (header field or actual).
        got: usize,
    },
    /// A field value outside its range.
    #[error("{ty:?} frame: {field} = {value} is out of range")]
    Field {
        /// The frame type.
        ty: FrameType,
        /// Field name, with channel index.
        field: String,
        /// The value.
        value: i64,
    },
}

impl DecodeError {
    /// Whether the error means the bytes were damaged (COBS, CRC, length, garbage), as opposed
    /// to an intact frame the receiver cannot accept (version, type, field range).
    pub fn is_corruption(&self) -> bool {
        matches!(
            self,
            DecodeError::Cobs(_)
                | DecodeError::TooShort(_)
                | DecodeError::Oversize(_)
                | DecodeError::Crc { .. }
        )
    }
}

struct W<'a>(&'a mut Vec<u8>);
impl W<'_> {
    fn u8(&mut self, v: u8) {
        self.0.push(v)
    }
    fn u16(&mut self, v: u16) {
        self.0.extend_from_slice(&v.to_le_bytes())
    }
    fn i16(&mut self, v: i16) {
        self.0.extend_from_slice(&v.to_le_bytes())
    }
    fn u32(&mut self, v: u32) {
        self.0.extend_from_slice(&v.to_le_bytes())
    }
    fn i32(&mut self, v: i32) {
        self.0.extend_from_slice(&v.to_le_bytes())
    }
    fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes())
    }
    fn options(&mut self, o: &LinkOptions) {
        self.u8(u8::from(o.compact_samples) | (u8::from(o.compact_commands) << 1));
        self.u8(o.sample_encoders);
        self.u8(o.sample_adcs);
        self.u8(o.repeat);
    }
    fn sample_head(&mut self, s: &SampleFrame) {
        self.u32(s.sequence);
        self.u64(s.unit_time_us);
        self.u16(s.status);
        self.u32(s.last_command_sequence);
        self.u32(s.command_latency_us);
    }
}

/// Appends the raw frame (header, body, CRC; no COBS) to `out`.
pub fn encode_frame_into(frame: &Frame, out: &mut Vec<u8>) {
    encode_versioned_into(VERSION, frame, out)
}

/// As [`encode_frame_into`] with another version byte in the header (for testing receivers
/// against frames of a future version; the body layout is version 1's).
pub fn encode_versioned_into(version: u8, frame: &Frame, out: &mut Vec<u8>) {
    let start = out.len();
    let ty = frame.frame_type();
    let body_len = frame.body_len();
    out.push(version);
    out.push(ty as u8);
    out.extend_from_slice(&(body_len as u16).to_le_bytes());
    let mut w = W(out);
    match frame {
        Frame::Hello(h) => {
            w.u32(h.requested_period_us);
            if h.options != LinkOptions::default() {
                w.options(&h.options);
            }
        }
        Frame::Info(i) => {
            w.u32(i.period_us);
            w.u32(i.min_period_us);
            let c = &i.channels;
            for v in [
                c.encoders,
                c.adcs,
                c.adc_bits,
                c.digital_in,
                c.captures,
                c.pwms,
                c.bldcs,
                c.dacs,
                c.dac_bits,
                c.digital_out,
                c.frequencies,
            ] {
                w.u8(v);
            }
            w.u16(i.watchdog_ticks);
            w.u64(i.unit_time_us);
            if i.options != LinkOptions::default() {
                w.options(&i.options);
            }
        }
        Frame::Sample(s) => {
            w.sample_head(s);
            s.encoder.iter().for_each(|&v| w.i32(v));
            s.adc.iter().for_each(|&v| w.u16(v));
            w.u8(s.digital_in);
            s.capture_period_us.iter().for_each(|&v| w.u32(v));
            s.capture_high_us.iter().for_each(|&v| w.u32(v));
        }
        Frame::CompactSample(c) => {
            let s = &c.sample;
            w.sample_head(s);
            w.u8(c.encoders);
            w.u8(c.adcs);
            for (i, &v) in s.encoder.iter().enumerate() {
                if c.encoders & (1 << i) != 0 {
                    w.i32(v);
                }
            }
            for (i, &v) in s.adc.iter().enumerate() {
                if c.adcs & (1 << i) != 0 {
                    w.u16(v);
                }
            }
        }
        Frame::Command(c) => {
            w.u32(c.sequence);
            w.u32(c.answers_sample);
            w.u8(c.flags);
            w.u16(c.watchdog_ticks);
            c.pwm.iter().for_each(|&v| w.i16(v));
            c.bldc.iter().for_each(|&v| w.i16(v));
            c.dac.iter().for_each(|&v| w.i16(v));
            w.u8(c.digital_out);
            c.frequency_hz.iter().for_each(|&v| w.u16(v));
        }
        Frame::CompactCommand(c) => {
            w.u32(c.sequence);
            w.u32(c.answers_sample);
            w.u8(c.flags);
            w.u16(c.watchdog_ticks);
            c.bldc.iter().for_each(|&v| w.i16(v));
        }
    }
    debug_assert_eq!(out.len() - start, HEADER_LEN + body_len);
    let crc = crc32fast::hash(&out[start..]);
    out.extend_from_slice(&crc.to_le_bytes());
}

/// One frame as a UDP datagram payload.
pub fn encode_datagram(frame: &Frame) -> Vec<u8> {
    let mut v = Vec::with_capacity(HEADER_LEN + 103 + CRC_LEN);
    encode_frame_into(frame, &mut v);
    v
}

/// Appends one frame for a byte stream to `out`: COBS of the raw frame, then `0x00`.
pub fn encode_stream_into(frame: &Frame, out: &mut Vec<u8>) {
    let mut raw = Vec::with_capacity(HEADER_LEN + 103 + CRC_LEN);
    encode_frame_into(frame, &mut raw);
    cobs::encode_into(&raw, out);
    out.push(0);
}

/// One frame for a byte stream (COBS + `0x00`).
pub fn encode_stream(frame: &Frame) -> Vec<u8> {
    let mut v = Vec::with_capacity(MAX_BLOCK_LEN);
    encode_stream_into(frame, &mut v);
    v
}

struct R<'a> {
    b: &'a [u8],
    i: usize,
}
impl R<'_> {
    // Lengths are checked before any read, so these index within bounds.
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut a = [0u8; N];
        a.copy_from_slice(&self.b[self.i..self.i + N]);
        self.i += N;
        a
    }
    fn u8(&mut self) -> u8 {
        self.take::<1>()[0]
    }
    fn u16(&mut self) -> u16 {
        u16::from_le_bytes(self.take())
    }
    fn i16(&mut self) -> i16 {
        i16::from_le_bytes(self.take())
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
    fn i32(&mut self) -> i32 {
        i32::from_le_bytes(self.take())
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }
    /// [`LinkOptions`], or the offending field and value.
    fn options(&mut self) -> Result<LinkOptions, (&'static str, i64)> {
        let fl = self.u8();
        let o = LinkOptions {
            compact_samples: fl & 1 != 0,
            compact_commands: fl & 2 != 0,
            sample_encoders: self.u8(),
            sample_adcs: self.u8(),
            repeat: self.u8(),
        };
        if fl & !3 != 0 {
            return Err(("options.flags", fl as i64));
        }
        if !o.compact_samples && (o.sample_encoders | o.sample_adcs) != 0 {
            return Err(("options.sample_encoders", o.sample_encoders as i64));
        }
        if !(1..=MAX_REPEAT).contains(&o.repeat) {
            return Err(("options.repeat", o.repeat as i64));
        }
        Ok(o)
    }
    fn sample_head(&mut self) -> SampleFrame {
        SampleFrame {
            sequence: self.u32(),
            unit_time_us: self.u64(),
            status: self.u16(),
            last_command_sequence: self.u32(),
            command_latency_us: self.u32(),
            ..SampleFrame::default()
        }
    }
}

/// Decodes one raw frame (a UDP datagram payload, or a COBS-decoded stream block).
///
/// Checks, in order: length ≥ 8, CRC, version, type, header length, body size, field ranges.
pub fn decode_datagram(bytes: &[u8]) -> Result<Frame, DecodeError> {
    let len = bytes.len();
    if len > MAX_FRAME_LEN {
        return Err(DecodeError::Oversize(len));
    }
    if len < HEADER_LEN + CRC_LEN {
        return Err(DecodeError::TooShort(len));
    }
    let (data, trailer) = bytes.split_at(len - CRC_LEN);
    let stated = u32::from_le_bytes([trailer[0], trailer[1], trailer[2], trailer[3]]);
    let computed = crc32fast::hash(data);
    if stated != computed {
        return Err(DecodeError::Crc { stated, computed });
    }
    if data[0] != VERSION {
        return Err(DecodeError::UnsupportedVersion { got: data[0] });
    }
    let ty = FrameType::from_u8(data[1]).ok_or(DecodeError::UnknownType(data[1]))?;
    let stated_len = u16::from_le_bytes([data[2], data[3]]) as usize;
    let body = &data[HEADER_LEN..];
    let expected = match ty {
        FrameType::Hello if body.len() == 8 => 8,
        FrameType::Info if body.len() == 33 => 33,
        FrameType::CompactSample if body.len() >= COMPACT_SAMPLE_FIXED_LEN => {
            COMPACT_SAMPLE_FIXED_LEN
                + 4 * body[22].count_ones() as usize
                + 2 * body[23].count_ones() as usize
        }
        _ => ty.body_len(),
    };
    if stated_len != body.len() || body.len() != expected {
        return Err(DecodeError::Length {
            ty,
            expected,
            got: if stated_len != body.len() {
                stated_len
            } else {
                body.len()
            },
        });
    }
    let mut r = R { b: body, i: 0 };
    let field = |field: String, value: i64| DecodeError::Field { ty, field, value };
    Ok(match ty {
        FrameType::Hello => {
            let p = r.u32();
            if p != 0 && p < MIN_PERIOD_US {
                return Err(field("requested_period_us".into(), p as i64));
            }
            let options = if body.len() == 8 {
                r.options().map_err(|(f, v)| field(f.into(), v))?
            } else {
                LinkOptions::default()
            };
            Frame::Hello(Hello {
                requested_period_us: p,
                options,
            })
        }
        FrameType::Info => {
            let period_us = r.u32();
            let min_period_us = r.u32();
            let c = ChannelCounts {
                encoders: r.u8(),
                adcs: r.u8(),
                adc_bits: r.u8(),
                digital_in: r.u8(),
                captures: r.u8(),
                pwms: r.u8(),
                bldcs: r.u8(),
                dacs: r.u8(),
                dac_bits: r.u8(),
                digital_out: r.u8(),
                frequencies: r.u8(),
            };
            if period_us == 0 {
                return Err(field("period_us".into(), 0));
            }
            let watchdog_ticks = r.u16();
            let unit_time_us = r.u64();
            let options = if body.len() == 33 {
                r.options().map_err(|(f, v)| field(f.into(), v))?
            } else {
                LinkOptions::default()
            };
            Frame::Info(Info {
                period_us,
                min_period_us,
                channels: c,
                watchdog_ticks,
                unit_time_us,
                options,
            })
        }
        FrameType::CompactSample => {
            let mut s = r.sample_head();
            if s.status & !status::ALL != 0 {
                return Err(field("status".into(), s.status as i64));
            }
            let encoders = r.u8();
            let adcs = r.u8();
            for (i, v) in s.encoder.iter_mut().enumerate() {
                if encoders & (1 << i) != 0 {
                    *v = r.i32();
                }
            }
            for (i, v) in s.adc.iter_mut().enumerate() {
                if adcs & (1 << i) != 0 {
                    *v = r.u16();
                    if *v > ADC_MAX {
                        return Err(field(format!("adc[{i}]"), *v as i64));
                    }
                }
            }
            Frame::CompactSample(CompactSample {
                encoders,
                adcs,
                sample: s,
            })
        }
        FrameType::CompactCommand => {
            let mut c = CommandFrame {
                sequence: r.u32(),
                answers_sample: r.u32(),
                flags: r.u8(),
                watchdog_ticks: r.u16(),
                ..CommandFrame::default()
            };
            if c.flags & !flags::ALL != 0 {
                return Err(field("flags".into(), c.flags as i64));
            }
            for (i, v) in c.bldc.iter_mut().enumerate() {
                *v = r.i16();
                if *v < -DUTY_FULL_SCALE {
                    return Err(field(format!("bldc[{i}]"), *v as i64));
                }
            }
            Frame::CompactCommand(c)
        }
        FrameType::Sample => {
            let mut s = r.sample_head();
            if s.status & !status::ALL != 0 {
                return Err(field("status".into(), s.status as i64));
            }
            for v in s.encoder.iter_mut() {
                *v = r.i32();
            }
            for (i, v) in s.adc.iter_mut().enumerate() {
                *v = r.u16();
                if *v > ADC_MAX {
                    return Err(field(format!("adc[{i}]"), *v as i64));
                }
            }
            s.digital_in = r.u8();
            for v in s.capture_period_us.iter_mut() {
                *v = r.u32();
            }
            for v in s.capture_high_us.iter_mut() {
                *v = r.u32();
            }
            Frame::Sample(s)
        }
        FrameType::Command => {
            let mut c = CommandFrame {
                sequence: r.u32(),
                answers_sample: r.u32(),
                flags: r.u8(),
                watchdog_ticks: r.u16(),
                ..CommandFrame::default()
            };
            if c.flags & !flags::ALL != 0 {
                return Err(field("flags".into(), c.flags as i64));
            }
            for (i, v) in c.pwm.iter_mut().enumerate() {
                *v = r.i16();
                if *v < -DUTY_FULL_SCALE {
                    return Err(field(format!("pwm[{i}]"), *v as i64));
                }
            }
            for (i, v) in c.bldc.iter_mut().enumerate() {
                *v = r.i16();
                if *v < -DUTY_FULL_SCALE {
                    return Err(field(format!("bldc[{i}]"), *v as i64));
                }
            }
            for (i, v) in c.dac.iter_mut().enumerate() {
                *v = r.i16();
                if v.abs() > DAC_FULL_SCALE {
                    return Err(field(format!("dac[{i}]"), *v as i64));
                }
            }
            c.digital_out = r.u8();
            for (i, v) in c.frequency_hz.iter_mut().enumerate() {
                *v = r.u16();
                if *v > FREQUENCY_MAX_HZ {
                    return Err(field(format!("frequency_hz[{i}]"), *v as i64));
                }
            }
            Frame::Command(c)
        }
    })
}

/// Splits a byte stream at `0x00` delimiters and decodes each block. Keeps at most
/// [`MAX_BLOCK_LEN`] bytes of an unfinished block; a longer run without a delimiter is
/// reported once as [`DecodeError::Oversize`] and skipped up to the next delimiter. Empty
/// blocks (consecutive delimiters) are ignored: a sender may send an extra `0x00` to
/// resynchronise a receiver.
#[derive(Debug, Default, Clone)]
pub struct StreamDecoder {
    block: Vec<u8>,
    raw: Vec<u8>,
    /// Bytes of the current block beyond [`MAX_BLOCK_LEN`] (being skipped).
    skipped: usize,
}

impl StreamDecoder {
    /// A decoder with empty buffers.
    pub fn new() -> Self {
        StreamDecoder {
            block: Vec::with_capacity(MAX_BLOCK_LEN),
            raw: Vec::with_capacity(MAX_FRAME_LEN),
            skipped: 0,
        }
    }

    /// Feeds bytes; calls `f` for every complete block, in order.
    pub fn push_with(&mut self, bytes: &[u8], mut f: impl FnMut(Result<Frame, DecodeError>)) {
        for &b in bytes {
            if b != 0 {
                if self.block.len() < MAX_BLOCK_LEN {
                    self.block.push(b);
                } else {
                    self.skipped += 1;
                }
                continue;
            }
            if self.skipped > 0 {
                f(Err(DecodeError::Oversize(self.block.len() + self.skipped)));
            } else if !self.block.is_empty() {
                f(match cobs::decode_into(&self.block, &mut self.raw) {
                    Ok(()) => decode_datagram(&self.raw),
                    Err(e) => Err(e.into()),
                });
            }
            self.block.clear();
            self.skipped = 0;
        }
    }

    /// Feeds bytes; returns the results of the blocks they complete.
    pub fn push(&mut self, bytes: &[u8]) -> Vec<Result<Frame, DecodeError>> {
        let mut v = Vec::new();
        self.push_with(bytes, |r| v.push(r));
        v
    }

    /// Bytes of an unfinished block held (including skipped ones).
    pub fn pending(&self) -> usize {
        self.block.len() + self.skipped
    }

    /// Drops an unfinished block (e.g. after a reconnect).
    pub fn reset(&mut self) {
        self.block.clear();
        self.skipped = 0;
    }
}

/// The fuzz target's check (also run over the committed corpus by `tests/fuzz_corpus.rs`):
/// feeds `data` to a [`StreamDecoder`] in chunks whose size the first byte picks, and whole to
/// [`decode_datagram`]; every frame that decodes must re-encode to a frame that decodes to the
/// same value. Panics only if the codec breaks that property (nothing else in it may panic).
pub fn fuzz_check(data: &[u8]) {
    let chunk = data.first().map_or(1, |&b| (b as usize % 64) + 1);
    let mut d = StreamDecoder::new();
    let mut check = |r: Result<Frame, DecodeError>| {
        if let Ok(f) = r {
            let again = decode_datagram(&encode_datagram(&f));
            assert_eq!(again, Ok(f), "re-encoded frame decodes differently");
            let mut s = StreamDecoder::new();
            assert_eq!(s.push(&encode_stream(&f)), vec![Ok(f)]);
        } else if let Err(e) = r {
            // Every error renders.
            let _ = e.to_string();
        }
    };
    for c in data.chunks(chunk) {
        d.push_with(c, &mut check);
    }
    assert!(d.pending() <= data.len());
    check(decode_datagram(data));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn body_lengths_match_the_layout_tables() {
        for f in [
            Frame::Hello(Hello::default()),
            Frame::Info(Info {
                period_us: 1000,
                min_period_us: 500,
                channels: ChannelCounts::LW_RCP02,
                watchdog_ticks: 3,
                unit_time_us: 0,
                options: LinkOptions::default(),
            }),
            Frame::Sample(SampleFrame::default()),
            Frame::Command(CommandFrame::default()),
        ] {
            let d = encode_datagram(&f);
            assert_eq!(d.len(), 8 + f.frame_type().body_len());
            assert_eq!(d[0], 1);
            assert_eq!(u16::from_le_bytes([d[2], d[3]]) as usize, d.len() - 8);
            assert_eq!(decode_datagram(&d).unwrap(), f);
        }
        // The sample is the largest frame and fits the limits.
        const { assert!(8 + 103 <= MAX_FRAME_LEN) };
    }

    #[test]
    fn golden_command_bytes() {
        // Written out by hand from the layout table: an independent check of field order.
        let c = CommandFrame {
            sequence: 0x0403_0201,
            answers_sample: 0x0807_0605,
            flags: flags::ARM,
            watchdog_ticks: 3,
            pwm: [1, 0, 0, 0, 0, 0, -1],
            bldc: [32767, -32767],
            dac: [8191, 0, 0, -8191],
            digital_out: 0xA5,
            frequency_hz: [40000, 0, 0, 1],
        };
        let d = encode_datagram(&Frame::Command(c));
        let mut expect = vec![1u8, 0x20, 46, 0, 1, 2, 3, 4, 5, 6, 7, 8, 1, 3, 0];
        expect.extend_from_slice(&[1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0xFF, 0xFF]);
        expect.extend_from_slice(&[0xFF, 0x7F, 0x01, 0x80]);
        expect.extend_from_slice(&[0xFF, 0x1F, 0, 0, 0, 0, 0x01, 0xE0]);
        expect.push(0xA5);
        expect.extend_from_slice(&[0x40, 0x9C, 0, 0, 0, 0, 1, 0]);
        assert_eq!(&d[..d.len() - 4], &expect[..]);
        // zlib's CRC-32 of the same bytes, computed independently (Python:
        // zlib.crc32(bytes(expect))).
        assert_eq!(
            u32::from_le_bytes(d[d.len() - 4..].try_into().unwrap()),
            crc32fast::hash(&expect)
        );
    }

    #[test]
    fn golden_compact_frames_and_link_options() {
        let mut full = SampleFrame {
            sequence: 0x0403_0201,
            unit_time_us: 0x0C0B_0A09_0807_0605,
            status: status::ARMED,
            last_command_sequence: 7,
            command_latency_us: 300,
            digital_in: 0xFF,
            ..SampleFrame::default()
        };
        full.encoder = [-1, 2, 3, 4, 5, 6, 7, 8];
        full.adc = [1, 2, 3, 4, 5, 6, 2048, 4095];
        let c = CompactSample::new(&full, 0b0000_0101, 0b1000_0000);
        // Not carried: zero.
        assert_eq!(c.sample.encoder, [-1, 0, 3, 0, 0, 0, 0, 0]);
        assert_eq!(c.sample.adc, [0, 0, 0, 0, 0, 0, 0, 4095]);
        assert_eq!(c.sample.digital_in, 0);
        let d = encode_datagram(&Frame::CompactSample(c));
        let mut expect = vec![1u8, 0x11, 34, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12];
        expect.extend_from_slice(&[8, 0, 7, 0, 0, 0, 0x2C, 0x01, 0, 0, 0b101, 0x80]);
        expect.extend_from_slice(&[0xFF, 0xFF, 0xFF, 0xFF, 3, 0, 0, 0, 0xFF, 0x0F]);
        assert_eq!(&d[..d.len() - 4], &expect[..]);
        assert_eq!(d.len(), 8 + 24 + 8 + 2);
        assert_eq!(decode_datagram(&d), Ok(Frame::CompactSample(c)));
        // The shipped configuration's sample: 4 encoders, 2 ADCs: 52 bytes (111 in full).
        let c = CompactSample::new(&full, 0x0F, 0xC0);
        assert_eq!(encode_datagram(&Frame::CompactSample(c)).len(), 52);
        // A body that does not match its masks is a length error.
        let mut bad = Vec::new();
        encode_frame_into(&Frame::CompactSample(c), &mut bad);
        bad[4 + 22] = 0x1F; // claims a fifth encoder
        let n = bad.len();
        let crc = crc32fast::hash(&bad[..n - 4]);
        bad[n - 4..].copy_from_slice(&crc.to_le_bytes());
        assert!(matches!(
            decode_datagram(&bad),
            Err(DecodeError::Length {
                expected: 48,
                got: 44,
                ..
            })
        ));

        // COMPACT_COMMAND: 15-byte body, BLDC duties only.
        let cmd = CommandFrame {
            sequence: 9,
            answers_sample: 8,
            flags: flags::ARM,
            watchdog_ticks: 3,
            bldc: [-32767, 5],
            dac: [1, 0, 0, 0],
            ..CommandFrame::default()
        };
        assert!(!fits_compact_command(&cmd));
        let k = compact_command(&cmd);
        assert!(fits_compact_command(&k));
        let d = encode_datagram(&Frame::CompactCommand(k));
        assert_eq!(d.len(), 23);
        assert_eq!(
            &d[..d.len() - 4],
            &[1, 0x21, 15, 0, 9, 0, 0, 0, 8, 0, 0, 0, 1, 3, 0, 0x01, 0x80, 5, 0]
        );
        assert_eq!(decode_datagram(&d), Ok(Frame::CompactCommand(k)));

        // HELLO: 4 bytes without options (1.0), 8 with (1.1).
        let h = Hello {
            requested_period_us: 1000,
            options: LinkOptions::default(),
        };
        assert_eq!(encode_datagram(&Frame::Hello(h)).len(), 12);
        let o = LinkOptions {
            compact_samples: true,
            sample_encoders: 0x0F,
            sample_adcs: 0xC0,
            compact_commands: true,
            repeat: 2,
        };
        let h = Hello { options: o, ..h };
        let d = encode_datagram(&Frame::Hello(h));
        assert_eq!(&d[2..4], &[8, 0]);
        assert_eq!(&d[8..12], &[3, 0x0F, 0xC0, 2]);
        assert_eq!(decode_datagram(&d), Ok(Frame::Hello(h)));
        // Out-of-range options are field errors.
        for (o, name) in [
            (LinkOptions { repeat: 0, ..o }, "options.repeat"),
            (LinkOptions { repeat: 4, ..o }, "options.repeat"),
            (
                LinkOptions {
                    compact_samples: false,
                    ..o
                },
                "options.sample_encoders",
            ),
        ] {
            let e = decode_datagram(&encode_datagram(&Frame::Hello(Hello { options: o, ..h })))
                .unwrap_err();
            assert!(
                matches!(e, DecodeError::Field { ref field, .. } if field == name),
                "{e}"
            );
        }
    }

    #[test]
    fn crc_is_the_zlib_crc32() {
        // The standard check value of CRC-32/ISO-HDLC.
        assert_eq!(crc32fast::hash(b"123456789"), 0xCBF4_3926);
    }

    #[test]
    fn future_version_is_a_clear_error_not_a_crc_error() {
        let mut d = Vec::new();
        encode_versioned_into(2, &Frame::Hello(Hello::default()), &mut d);
        let e = decode_datagram(&d).unwrap_err();
        assert_eq!(e, DecodeError::UnsupportedVersion { got: 2 });
        assert!(!e.is_corruption());
        assert!(e.to_string().contains("version 2"), "{e}");
        // Through the stream decoder too.
        let mut s = Vec::new();
        crate::cobs::encode_into(&d, &mut s);
        s.push(0);
        assert_eq!(StreamDecoder::new().push(&s), vec![Err(e)]);
    }

    #[test]
    fn out_of_range_fields_are_rejected() {
        let mut c = CommandFrame::default();
        c.dac[2] = 8192;
        let e = decode_datagram(&encode_datagram(&Frame::Command(c))).unwrap_err();
        assert!(
            matches!(e, DecodeError::Field { ref field, value: 8192, .. } if field == "dac[2]")
        );
        let c = CommandFrame {
            flags: 0x80,
            ..Default::default()
        };
        assert!(decode_datagram(&encode_datagram(&Frame::Command(c))).is_err());
        let mut s = SampleFrame::default();
        s.adc[7] = 4096;
        assert!(decode_datagram(&encode_datagram(&Frame::Sample(s))).is_err());
        let h = Hello {
            requested_period_us: 499,
            ..Hello::default()
        };
        assert!(decode_datagram(&encode_datagram(&Frame::Hello(h))).is_err());
    }

    #[test]
    fn scaling_helpers() {
        assert_eq!(duty_to_code(1.0), Some(32767));
        assert_eq!(duty_to_code(-0.5), Some(-16384));
        assert_eq!(duty_to_code(f32::NAN), None);
        assert_eq!(duty_to_code(1.01), None);
        assert_eq!(volts_to_dac_code(10.0), Some(8191));
        assert_eq!(volts_to_dac_code(-10.5), None);
        assert!((dac_code_to_volts(4096) - 5.0006).abs() < 1e-3);
        assert!((code_to_duty(-32767) + 1.0).abs() < 1e-7);
    }

    #[test]
    fn oversize_blocks_are_skipped_once() {
        let mut d = StreamDecoder::new();
        let junk = vec![0x55u8; 1000];
        assert!(d.push(&junk).is_empty());
        assert!(d.pending() == 1000);
        let r = d.push(&[0]);
        assert_eq!(r, vec![Err(DecodeError::Oversize(1000))]);
        let f = Frame::Sample(SampleFrame::default());
        assert_eq!(d.push(&encode_stream(&f)), vec![Ok(f)]);
    }
}
