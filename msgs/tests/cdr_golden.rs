//! Golden-bytes CDR tests: each sample message serialises to exactly the bytes an independent
//! implementation (Cyclone DDS's Python IDL, `golden/make_golden.py`) produced, and those bytes
//! decode back to the same value.

use pendulum_msgs::*;

mod samples;

fn golden(name: &str) -> Vec<u8> {
    let path = format!("{}/tests/golden/{name}.hex", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let hex: String = text.split_whitespace().collect();
    (0..hex.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&hex[i..i + 2], 16).unwrap())
        .collect()
}

fn check<T: RosMessage + PartialEq + std::fmt::Debug>(value: T) {
    let name = T::DEF.name;
    let bytes = to_cdr(&value).unwrap();
    assert_eq!(
        bytes,
        golden(name),
        "{name}: bytes differ from golden/{name}.hex"
    );
    let back: T = from_cdr(&bytes).unwrap();
    assert_eq!(back, value, "{name}: round trip");
}

#[test]
fn time() {
    check(samples::time());
}
#[test]
fn header() {
    check(samples::header());
}
#[test]
fn rcp_sample() {
    check(samples::rcp_sample());
}
#[test]
fn rcp_command() {
    check(samples::rcp_command());
}
#[test]
fn plan() {
    check(samples::plan());
}
#[test]
fn controller_status() {
    check(samples::controller_status());
}
#[test]
fn string() {
    check(samples::string());
}
#[test]
fn joint_state() {
    check(samples::joint_state());
}
#[test]
fn clock() {
    check(samples::clock());
}
#[test]
fn diagnostic_array() {
    check(samples::diagnostic_array());
}

#[test]
fn bad_payloads_are_errors_not_panics() {
    assert!(matches!(
        from_cdr::<RcpSample>(&[0, 1]),
        Err(CdrError::TooShort(2))
    ));
    assert!(matches!(
        from_cdr::<RcpSample>(&[0, 7, 0, 0, 1, 2, 3]),
        Err(CdrError::Encapsulation(_))
    ));
    let full = to_cdr(&samples::rcp_sample()).unwrap();
    for cut in 4..full.len() {
        assert!(
            from_cdr::<RcpSample>(&full[..cut]).is_err(),
            "cut at {cut} decoded"
        );
    }
    // A string length pointing past the end.
    let mut js = to_cdr(&samples::joint_state()).unwrap();
    js[4 + 12] = 0xff;
    assert!(from_cdr::<JointState>(&js).is_err());
}
