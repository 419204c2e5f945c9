//! The `.msg` files are the source of truth: parse each one and check that the Rust struct
//! serialises exactly those fields, in that order, with those types.
//!
//! The Rust side is read through serde (a serializer that records field names and primitive
//! types), so the check sees what actually goes on the wire, not a hand-written field list.

use pendulum_msgs::*;
use serde::ser::{self, Serialize};

mod samples;

// ---------------------------------------------------------------------------------------------
// .msg parsing

#[derive(Debug, Clone, PartialEq)]
enum MsgType {
    Prim(String),
    Nested(String), // "pkg/Type"
}

#[derive(Debug, Clone, PartialEq)]
enum Card {
    One,
    Array(usize),
    Seq,
}

#[derive(Debug, Clone)]
struct Field {
    ty: MsgType,
    card: Card,
    name: String,
}

const PRIMS: &[&str] = &[
    "bool", "byte", "char", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64",
    "uint64", "float32", "float64", "string",
];

fn parse_msg(package: &str, text: &str) -> Vec<Field> {
    let mut out = Vec::new();
    for raw in text.lines() {
        let line = raw.split('#').next().unwrap().trim();
        if line.is_empty() {
            continue;
        }
        let mut parts = line.split_whitespace();
        let ty = parts.next().unwrap();
        let rest: String = parts.collect::<Vec<_>>().join(" ");
        if rest.contains('=') {
            continue; // constant
        }
        let name = rest
            .split_whitespace()
            .next()
            .expect("field name")
            .to_string();
        let (base, card) = match ty.find('[') {
            None => (ty, Card::One),
            Some(i) => {
                let inner = &ty[i + 1..ty.len() - 1];
                let card = if inner.is_empty() || inner.starts_with("<=") {
                    Card::Seq
                } else {
                    Card::Array(inner.parse().expect("array size"))
                };
                (&ty[..i], card)
            }
        };
        let ty = if PRIMS.contains(&base) {
            MsgType::Prim(base.to_string())
        } else if base == "Header" {
            MsgType::Nested("std_msgs/Header".into())
        } else if base.contains('/') {
            MsgType::Nested(base.to_string())
        } else {
            MsgType::Nested(format!("{package}/{base}"))
        };
        out.push(Field { ty, card, name });
    }
    out
}

// ---------------------------------------------------------------------------------------------
// Shape of a Rust value as serde sees it

#[derive(Debug, Clone, PartialEq)]
enum Shape {
    Prim(&'static str),
    Array(Box<Shape>, usize),
    Seq(Box<Shape>),
    Struct(&'static str, Vec<(&'static str, Shape)>),
}

#[derive(Debug)]
struct E(String);
impl std::fmt::Display for E {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}
impl std::error::Error for E {}
impl ser::Error for E {
    fn custom<T: std::fmt::Display>(msg: T) -> Self {
        E(msg.to_string())
    }
}

struct ShapeSer;

struct Collect {
    items: Vec<Shape>,
    tuple: bool,
}

struct StructCollect {
    name: &'static str,
    fields: Vec<(&'static str, Shape)>,
}

fn unsupported<T>(what: &str) -> Result<T, E> {
    Err(E(format!("{what} has no ROS 2 message equivalent")))
}

impl ser::Serializer for ShapeSer {
    type Ok = Shape;
    type Error = E;
    type SerializeSeq = Collect;
    type SerializeTuple = Collect;
    type SerializeTupleStruct = ser::Impossible<Shape, E>;
    type SerializeTupleVariant = ser::Impossible<Shape, E>;
    type SerializeMap = ser::Impossible<Shape, E>;
    type SerializeStruct = StructCollect;
    type SerializeStructVariant = ser::Impossible<Shape, E>;

    fn serialize_bool(self, _: bool) -> Result<Shape, E> {
        Ok(Shape::Prim("bool"))
    }
    fn serialize_i8(self, _: i8) -> Result<Shape, E> {
        Ok(Shape::Prim("int8"))
    }
    fn serialize_i16(self, _: i16) -> Result<Shape, E> {
        Ok(Shape::Prim("int16"))
    }
    fn serialize_i32(self, _: i32) -> Result<Shape, E> {
        Ok(Shape::Prim("int32"))
    }
    fn serialize_i64(self, _: i64) -> Result<Shape, E> {
        Ok(Shape::Prim("int64"))
    }
    fn serialize_u8(self, _: u8) -> Result<Shape, E> {
        Ok(Shape::Prim("uint8"))
    }
    fn serialize_u16(self, _: u16) -> Result<Shape, E> {
        Ok(Shape::Prim("uint16"))
    }
    fn serialize_u32(self, _: u32) -> Result<Shape, E> {
        Ok(Shape::Prim("uint32"))
    }
    fn serialize_u64(self, _: u64) -> Result<Shape, E> {
        Ok(Shape::Prim("uint64"))
    }
    fn serialize_f32(self, _: f32) -> Result<Shape, E> {
        Ok(Shape::Prim("float32"))
    }
    fn serialize_f64(self, _: f64) -> Result<Shape, E> {
        Ok(Shape::Prim("float64"))
    }
    fn serialize_char(self, _: char) -> Result<Shape, E> {
        unsupported("char")
    }
    fn serialize_str(self, _: &str) -> Result<Shape, E> {
        Ok(Shape::Prim("string"))
    }
    fn serialize_bytes(self, _: &[u8]) -> Result<Shape, E> {
        Ok(Shape::Seq(Box::new(Shape::Prim("uint8"))))
    }
    fn serialize_none(self) -> Result<Shape, E> {
        unsupported("Option")
    }
    fn serialize_some<T: ?Sized + Serialize>(self, _: &T) -> Result<Shape, E> {
        unsupported("Option")
    }
    fn serialize_unit(self) -> Result<Shape, E> {
        unsupported("()")
    }
    fn serialize_unit_struct(self, _: &'static str) -> Result<Shape, E> {
        unsupported("unit struct")
    }
    fn serialize_unit_variant(self, _: &'static str, _: u32, _: &'static str) -> Result<Shape, E> {
        unsupported("enum")
    }
    fn serialize_newtype_struct<T: ?Sized + Serialize>(
        self,
        _: &'static str,
        v: &T,
    ) -> Result<Shape, E> {
        v.serialize(ShapeSer)
    }
    fn serialize_newtype_variant<T: ?Sized + Serialize>(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: &T,
    ) -> Result<Shape, E> {
        unsupported("enum")
    }
    fn serialize_seq(self, _: Option<usize>) -> Result<Collect, E> {
        Ok(Collect {
            items: vec![],
            tuple: false,
        })
    }
    fn serialize_tuple(self, _: usize) -> Result<Collect, E> {
        Ok(Collect {
            items: vec![],
            tuple: true,
        })
    }
    fn serialize_tuple_struct(
        self,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeTupleStruct, E> {
        unsupported("tuple struct")
    }
    fn serialize_tuple_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeTupleVariant, E> {
        unsupported("enum")
    }
    fn serialize_map(self, _: Option<usize>) -> Result<Self::SerializeMap, E> {
        unsupported("map")
    }
    fn serialize_struct(self, name: &'static str, _: usize) -> Result<StructCollect, E> {
        Ok(StructCollect {
            name,
            fields: vec![],
        })
    }
    fn serialize_struct_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeStructVariant, E> {
        unsupported("enum")
    }
}

impl Collect {
    fn finish(self) -> Result<Shape, E> {
        let first = self
            .items
            .first()
            .cloned()
            .ok_or_else(|| E("sample value has an empty sequence; fill it".into()))?;
        if self.items.iter().any(|s| *s != first) {
            return Err(E("heterogeneous sequence".into()));
        }
        Ok(if self.tuple {
            Shape::Array(Box::new(first), self.items.len())
        } else {
            Shape::Seq(Box::new(first))
        })
    }
}

impl ser::SerializeSeq for Collect {
    type Ok = Shape;
    type Error = E;
    fn serialize_element<T: ?Sized + Serialize>(&mut self, v: &T) -> Result<(), E> {
        self.items.push(v.serialize(ShapeSer)?);
        Ok(())
    }
    fn end(self) -> Result<Shape, E> {
        self.finish()
    }
}

impl ser::SerializeTuple for Collect {
    type Ok = Shape;
    type Error = E;
    fn serialize_element<T: ?Sized + Serialize>(&mut self, v: &T) -> Result<(), E> {
        self.items.push(v.serialize(ShapeSer)?);
        Ok(())
    }
    fn end(self) -> Result<Shape, E> {
        self.finish()
    }
}

impl ser::SerializeStruct for StructCollect {
    type Ok = Shape;
    type Error = E;
    fn serialize_field<T: ?Sized + Serialize>(&mut self, k: &'static str, v: &T) -> Result<(), E> {
        self.fields.push((k, v.serialize(ShapeSer)?));
        Ok(())
    }
    fn end(self) -> Result<Shape, E> {
        Ok(Shape::Struct(self.name, self.fields))
    }
}

// ---------------------------------------------------------------------------------------------
// Comparison

fn def_by_short_name(short: &str) -> &'static MsgDef {
    all_defs()
        .into_iter()
        .find(|d| d.short_name() == short)
        .unwrap_or_else(|| panic!("no definition for {short}"))
}

fn prim_matches(msg: &str, rust: &str) -> bool {
    msg == rust || (msg == "byte" && rust == "uint8") || (msg == "char" && rust == "uint8")
}

/// Compares a struct's shape with a definition; returns the list of disagreements.
fn compare(def: &MsgDef, shape: &Shape, path: &str, errs: &mut Vec<String>) {
    let Shape::Struct(rust_name, fields) = shape else {
        errs.push(format!("{path}: Rust value is not a struct"));
        return;
    };
    if *rust_name != def.name {
        errs.push(format!(
            "{path}: Rust struct {rust_name} stands for {}",
            def.short_name()
        ));
    }
    let msg_fields = parse_msg(def.package, def.text);
    if msg_fields.len() != fields.len() {
        errs.push(format!(
            "{path}: {} has {} fields, the Rust struct {}",
            def.short_name(),
            msg_fields.len(),
            fields.len()
        ));
    }
    for (mf, (rname, rshape)) in msg_fields.iter().zip(fields) {
        let p = format!("{path}.{}", mf.name);
        if mf.name != *rname {
            errs.push(format!("{p}: Rust field is named {rname}"));
            continue;
        }
        let elem = match (&mf.card, rshape) {
            (Card::One, s) => s,
            (Card::Array(n), Shape::Array(e, m)) if n == m => e.as_ref(),
            (Card::Seq, Shape::Seq(e)) => e.as_ref(),
            (c, s) => {
                errs.push(format!("{p}: .msg cardinality {c:?}, Rust {s:?}"));
                continue;
            }
        };
        match (&mf.ty, elem) {
            (MsgType::Prim(m), Shape::Prim(r)) if prim_matches(m, r) => {}
            (MsgType::Nested(n), s @ Shape::Struct(..)) => {
                compare(def_by_short_name(n), s, &p, errs)
            }
            (t, s) => errs.push(format!("{p}: .msg type {t:?}, Rust {s:?}")),
        }
    }
}

fn check<T: RosMessage>(value: &T) {
    let shape = value.serialize(ShapeSer).expect("shape");
    let mut errs = vec![];
    compare(T::DEF, &shape, T::DEF.name, &mut errs);
    assert!(
        errs.is_empty(),
        "{} disagrees:\n{}",
        T::DEF.name,
        errs.join("\n")
    );
}

#[test]
fn every_struct_matches_its_msg_definition() {
    check(&samples::rcp_sample());
    check(&samples::rcp_command());
    check(&samples::plan());
    check(&samples::controller_status());
    check(&samples::string());
    check(&samples::joint_state());
    check(&samples::clock());
    check(&samples::diagnostic_array());
    check(&samples::time());
    check(&samples::header());
    check(&samples::tf_message());
}

#[test]
fn package_msg_files_are_the_ones_the_crate_embeds() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("msg");
    let mut on_disk: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".msg"))
        .collect();
    on_disk.sort();
    let mut embedded: Vec<String> = all_defs()
        .into_iter()
        .filter(|d| d.package == "pendulum_msgs")
        .map(|d| format!("{}.msg", d.name))
        .collect();
    embedded.sort();
    assert_eq!(on_disk, embedded, "msg/ and the crate's types differ");
    // And CMakeLists.txt generates every one of them.
    let cmake = std::fs::read_to_string(dir.parent().unwrap().join("CMakeLists.txt")).unwrap();
    for f in &on_disk {
        assert!(
            cmake.contains(&format!("\"msg/{f}\"")),
            "CMakeLists.txt does not list msg/{f}"
        );
    }
}

#[test]
fn the_checker_catches_a_mismatch() {
    // A struct whose second field has the wrong type must be reported.
    #[derive(serde::Serialize)]
    struct Time {
        sec: i32,
        nanosec: i64,
    }
    let shape = Time { sec: 0, nanosec: 0 }.serialize(ShapeSer).unwrap();
    let mut errs = vec![];
    compare(&std_types::TIME_DEF, &shape, "Time", &mut errs);
    assert_eq!(errs.len(), 1, "{errs:?}");
    assert!(errs[0].contains("nanosec"), "{errs:?}");
}

#[test]
fn schema_text_has_dependencies_depth_first() {
    let s = JointState::schema_text();
    let sep = "=".repeat(80);
    let expected = format!(
        "{}\n{sep}\nMSG: std_msgs/Header\n{}\n{sep}\nMSG: builtin_interfaces/Time\n{}\n",
        JOINT_STATE_DEF_TEXT.trim_end(),
        std_types::HEADER_DEF.text.trim_end(),
        std_types::TIME_DEF.text.trim_end()
    );
    assert_eq!(s, expected);
    assert_eq!(JointState::type_name(), "sensor_msgs/msg/JointState");
    assert_eq!(
        RcpSample::dds_type_name(),
        "pendulum_msgs::msg::dds_::RcpSample_"
    );
    // Header (and Time) appear once in DiagnosticArray, though two paths reach Time.
    let d = DiagnosticArray::schema_text();
    assert_eq!(d.matches("MSG: builtin_interfaces/Time").count(), 1);
    assert_eq!(d.matches("MSG: ").count(), 4);
}

const JOINT_STATE_DEF_TEXT: &str = std_types::JOINT_STATE_DEF.text;
