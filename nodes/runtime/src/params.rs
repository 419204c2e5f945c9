//! Node parameters, as ROS 2 parameters: a node declares its settings ([`ParamDecl`]: name,
//! value, description, range, read-only) through [`Node::parameters`](crate::Node::parameters)
//! and decides on a change through [`Node::set_parameter`](crate::Node::set_parameter). The
//! DDS executor serves them with the `rcl_interfaces` parameter services (`ros2 param`,
//! rclpy's parameter client); the checks every request gets first — known name, same type,
//! inside the range, not read-only — are [`ParamDecl::check`], so a node only decides what
//! depends on its state.

/// A parameter value (the ROS 2 types the nodes use).
#[derive(Debug, Clone, PartialEq)]
pub enum ParamValue {
    /// `bool`.
    Bool(bool),
    /// `integer` (int64).
    Integer(i64),
    /// `double`.
    Double(f64),
    /// `string`.
    String(String),
}

impl ParamValue {
    /// The ROS type name (`ros2 param describe` prints it).
    pub fn type_name(&self) -> &'static str {
        match self {
            ParamValue::Bool(_) => "bool",
            ParamValue::Integer(_) => "integer",
            ParamValue::Double(_) => "double",
            ParamValue::String(_) => "string",
        }
    }
}

impl std::fmt::Display for ParamValue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ParamValue::Bool(b) => write!(f, "{b}"),
            ParamValue::Integer(i) => write!(f, "{i}"),
            ParamValue::Double(d) => write!(f, "{d}"),
            ParamValue::String(s) => write!(f, "{s:?}"),
        }
    }
}

/// The allowed values of a numeric parameter, inclusive; `step` 0: any value in between
/// (ROS 2's `IntegerRange` / `FloatingPointRange`).
#[derive(Debug, Clone, PartialEq)]
pub enum ParamRange {
    /// For an integer parameter.
    Integer {
        /// Lowest value.
        from: i64,
        /// Highest value.
        to: i64,
        /// Allowed values are `from + k * step` (0: all).
        step: i64,
    },
    /// For a double parameter.
    Double {
        /// Lowest value.
        from: f64,
        /// Highest value.
        to: f64,
        /// Allowed values are `from + k * step` (0: all).
        step: f64,
    },
}

/// One declared parameter.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamDecl {
    /// Name, e.g. `rate_hz`.
    pub name: String,
    /// Current value (its type is the parameter's type).
    pub value: ParamValue,
    /// What it is, with its unit.
    pub description: String,
    /// Plain-language constraints beyond the range (e.g. "only while idle").
    pub constraints: String,
    /// Allowed values of a numeric parameter.
    pub range: Option<ParamRange>,
    /// Fixed for the run (set on the command line).
    pub read_only: bool,
}

impl ParamDecl {
    /// A parameter that can be changed, without range.
    pub fn new(name: &str, value: ParamValue, description: &str) -> Self {
        ParamDecl {
            name: name.to_string(),
            value,
            description: description.to_string(),
            constraints: String::new(),
            range: None,
            read_only: false,
        }
    }

    /// A parameter fixed for the run.
    pub fn read_only(name: &str, value: ParamValue, description: &str) -> Self {
        ParamDecl {
            read_only: true,
            constraints: "set on the command line; fixed for the run".into(),
            ..Self::new(name, value, description)
        }
    }

    /// With an integer range (step 0: any).
    pub fn int_range(mut self, from: i64, to: i64, step: i64) -> Self {
        self.range = Some(ParamRange::Integer { from, to, step });
        self
    }

    /// With a floating-point range (step 0: any).
    pub fn double_range(mut self, from: f64, to: f64, step: f64) -> Self {
        self.range = Some(ParamRange::Double { from, to, step });
        self
    }

    /// With a plain-language constraint.
    pub fn constraints(mut self, c: &str) -> Self {
        self.constraints = c.to_string();
        self
    }

    /// Whether `v` may replace the value as far as the declaration goes: not read-only, the
    /// same type, finite, inside the range. `Err` says why not.
    pub fn check(&self, v: &ParamValue) -> Result<(), String> {
        if self.read_only {
            return Err(format!("{} is read-only ({})", self.name, self.constraints));
        }
        if std::mem::discriminant(v) != std::mem::discriminant(&self.value) {
            return Err(format!(
                "{} is of type {}, not {}",
                self.name,
                self.value.type_name(),
                v.type_name()
            ));
        }
        match (v, &self.range) {
            (ParamValue::Double(x), _) if !x.is_finite() => {
                Err(format!("{} must be finite, not {x}", self.name))
            }
            (ParamValue::Integer(x), Some(ParamRange::Integer { from, to, step })) => {
                if x < from || x > to {
                    Err(format!("{} = {x} is outside [{from}, {to}]", self.name))
                } else if *step > 0 && (x - from) % step != 0 {
                    Err(format!("{} = {x} is not {from} + k * {step}", self.name))
                } else {
                    Ok(())
                }
            }
            (ParamValue::Double(x), Some(ParamRange::Double { from, to, step })) => {
                if x < from || x > to {
                    Err(format!("{} = {x} is outside [{from}, {to}]", self.name))
                } else if *step > 0.0 {
                    let k = (x - from) / step;
                    if (k - k.round()).abs() > 1e-9 * k.abs().max(1.0) {
                        Err(format!("{} = {x} is not {from} + k * {step}", self.name))
                    } else {
                        Ok(())
                    }
                } else {
                    Ok(())
                }
            }
            _ => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checks_type_range_step_and_read_only() {
        let d =
            ParamDecl::new("gain", ParamValue::Double(1.0), "a gain").double_range(0.0, 2.0, 0.0);
        assert!(d.check(&ParamValue::Double(1.5)).is_ok());
        assert!(d
            .check(&ParamValue::Double(2.5))
            .unwrap_err()
            .contains("outside [0, 2]"));
        assert!(d
            .check(&ParamValue::Double(f64::NAN))
            .unwrap_err()
            .contains("finite"));
        assert!(d
            .check(&ParamValue::Integer(1))
            .unwrap_err()
            .contains("of type double"));
        let i = ParamDecl::new("n", ParamValue::Integer(10), "a count").int_range(0, 100, 10);
        assert!(i.check(&ParamValue::Integer(30)).is_ok());
        assert!(i
            .check(&ParamValue::Integer(35))
            .unwrap_err()
            .contains("k * 10"));
        let r = ParamDecl::read_only("rate_hz", ParamValue::Double(1000.0), "rate");
        assert!(r
            .check(&ParamValue::Double(1000.0))
            .unwrap_err()
            .contains("read-only"));
        let s = ParamDecl::new("label", ParamValue::String("a".into()), "text");
        assert!(s.check(&ParamValue::String("b".into())).is_ok());
    }
}
