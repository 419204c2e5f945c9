//! The ROS 2 parameter services of an executor's node: `list_parameters`, `get_parameters`,
//! `get_parameter_types`, `describe_parameters`, `set_parameters` and
//! `set_parameters_atomically` (`rcl_interfaces/srv/*`) under the node's name, serving the
//! node's [`ParamDecl`]s, so that `ros2 param list|get|describe|set` and rclpy's parameter
//! client work against it.
//!
//! ros2-client's own parameter services (`NodeOptions::start_parameter_services`) answer
//! `describe_parameters` from the value alone (no description, no range, no read-only) and
//! apply a set on the spinner's thread; these are served on the executor's thread instead,
//! between handlers, so the node decides on a change with its state at hand
//! ([`Node::set_parameter`](pendulum_runtime::Node::set_parameter)).
//!
//! The request/reply mapping is the one rmw_fastrtps_cpp (Jazzy's default middleware) uses:
//! ros2-client's `ServiceMapping::Enhanced` — topics `rq/<node>/<service>Request` and
//! `rr/<node>/<service>Reply`, no header in the payload, the request's identity in the
//! reply's related-sample-identity inline QoS. rmw_cyclonedds_cpp puts a header in the
//! payload instead (`ServiceMapping::Cyclone`), so a Cyclone DDS ROS 2 client does not talk
//! to these services.
//!
//! Every change a set applies is published on `/parameter_events`
//! (`rcl_interfaces/msg/ParameterEvent`, rcl's QoS for it: reliable, volatile, keep last
//! 1000), stamped with the executor's clock, as rclcpp and rclpy nodes do, so that
//! `ros2 param` tools and the recorder see it.

use pendulum_runtime::{AnyNode, ParamDecl, ParamRange, ParamValue};
use ros2_client::parameters::raw;
use ros2_client::rcl_interfaces::{
    DescribeParametersRequest, DescribeParametersResponse, GetParameterTypesRequest,
    GetParameterTypesResponse, GetParametersRequest, GetParametersResponse, ListParametersRequest,
    ListParametersResponse, ListParametersResult, SetParametersAtomicallyResponse,
    SetParametersRequest, SetParametersResponse,
};
use ros2_client::{
    MessageTypeName, Name, Publisher, QosProfile, Server, ServiceMapping, ServiceTypeName,
};

use crate::mio1::{Interest, Registry, Token};
use crate::{RosError, RosNode};

/// Services per node (tokens `base..base + SERVICES`).
pub const SERVICES: usize = 6;

/// The parameter services of one node and the values they serve.
pub struct ParamServices {
    node_name: String,
    decls: Vec<ParamDecl>,
    list: Server<ListParametersRequest, ListParametersResponse>,
    get: Server<GetParametersRequest, GetParametersResponse>,
    types: Server<GetParameterTypesRequest, GetParameterTypesResponse>,
    describe: Server<DescribeParametersRequest, DescribeParametersResponse>,
    set: Server<SetParametersRequest, SetParametersResponse>,
    set_atomically: Server<SetParametersRequest, SetParametersAtomicallyResponse>,
    /// `/parameter_events` (none if DDS refused the writer: the sets still work).
    events: Option<Publisher<raw::ParameterEvent>>,
    /// Changes applied by the request being served, for its event.
    changed: Vec<raw::Parameter>,
}

/// rcl's `rmw_qos_profile_parameter_events`: reliable, volatile, keep last 1000.
fn events_qos() -> QosProfile {
    QosProfile::publisher_default().history(ros2_client::qos::History::KeepLast { depth: 1000 })
}

fn events_writer(ros: &mut RosNode) -> Result<Publisher<raw::ParameterEvent>, String> {
    let q = events_qos();
    let name = Name::new("/", "parameter_events").map_err(|e| format!("{e:?}"))?;
    let topic = ros
        .node
        .create_topic(
            &name,
            MessageTypeName::new("rcl_interfaces", "ParameterEvent"),
            &q,
        )
        .map_err(|e| e.to_string())?;
    ros.node
        .create_publisher::<raw::ParameterEvent>(&topic, Some(q))
        .map_err(|e| e.to_string())
}

fn server<Q, P>(ros: &mut RosNode, service: &str, ty: &str) -> Result<Server<Q, P>, RosError>
where
    Q: ros2_client::Message + Clone + 'static,
    P: ros2_client::Message + 'static,
{
    let full = ros.node_name.fully_qualified_name();
    let name = Name::new(&full, service).map_err(|e| RosError::BadName {
        name: format!("{full}/{service}"),
        reason: format!("{e:?}"),
    })?;
    // rclcpp/rclpy's service QoS (rmw_qos_profile_services_default): reliable, volatile,
    // keep last 10.
    let qos =
        QosProfile::publisher_default().history(ros2_client::qos::History::KeepLast { depth: 10 });
    ros.node
        .create_server(
            ServiceMapping::Enhanced,
            &name,
            &ServiceTypeName::new("rcl_interfaces", ty),
            qos.clone(),
            qos,
        )
        .map_err(|e| RosError::Dds {
            what: format!("service {full}/{service}"),
            reason: e.to_string(),
        })
}

/// Our value in the wire form.
fn to_raw(v: &ParamValue) -> raw::ParameterValue {
    let mut r = raw::ParameterValue {
        ptype: raw::ParameterType::NOT_SET,
        boolean_value: false,
        int_value: 0,
        double_value: 0.0,
        string_value: String::new(),
        byte_array: Vec::new(),
        bool_array: Vec::new(),
        int_array: Vec::new(),
        double_array: Vec::new(),
        string_array: Vec::new(),
    };
    match v {
        ParamValue::Bool(b) => {
            r.ptype = raw::ParameterType::BOOL;
            r.boolean_value = *b;
        }
        ParamValue::Integer(i) => {
            r.ptype = raw::ParameterType::INTEGER;
            r.int_value = *i;
        }
        ParamValue::Double(d) => {
            r.ptype = raw::ParameterType::DOUBLE;
            r.double_value = *d;
        }
        ParamValue::String(s) => {
            r.ptype = raw::ParameterType::STRING;
            r.string_value = s.clone();
        }
    }
    r
}

/// A wire value as ours; `Err` names a type the nodes have no parameter of.
fn from_raw(r: &raw::ParameterValue) -> Result<ParamValue, String> {
    Ok(match r.ptype {
        raw::ParameterType::BOOL => ParamValue::Bool(r.boolean_value),
        raw::ParameterType::INTEGER => ParamValue::Integer(r.int_value),
        raw::ParameterType::DOUBLE => ParamValue::Double(r.double_value),
        raw::ParameterType::STRING => ParamValue::String(r.string_value.clone()),
        raw::ParameterType::NOT_SET => return Err("a parameter cannot be undeclared".into()),
        t => return Err(format!("parameter type {t} is not used by this node")),
    })
}

fn type_of(v: &ParamValue) -> u8 {
    to_raw(v).ptype
}

fn describe(d: &ParamDecl) -> raw::ParameterDescriptor {
    let (integer_range, floating_point_range) = match &d.range {
        Some(ParamRange::Integer { from, to, step }) => (
            vec![raw::IntegerRange {
                from_value: *from,
                to_value: *to,
                step: (*step).max(0),
            }],
            vec![],
        ),
        Some(ParamRange::Double { from, to, step }) => (
            vec![],
            vec![raw::FloatingPointRange {
                from_value: *from,
                to_value: *to,
                step: *step,
            }],
        ),
        None => (vec![], vec![]),
    };
    raw::ParameterDescriptor {
        name: d.name.clone(),
        r#type: type_of(&d.value),
        description: d.description.clone(),
        additional_constraints: d.constraints.clone(),
        read_only: d.read_only,
        dynamic_typing: false,
        floating_point_range,
        integer_range,
    }
}

fn result(r: Result<(), String>) -> raw::SetParametersResult {
    match r {
        Ok(()) => raw::SetParametersResult {
            successful: true,
            reason: String::new(),
        },
        Err(reason) => raw::SetParametersResult {
            successful: false,
            reason,
        },
    }
}

impl ParamServices {
    /// The six services of `ros`, serving `decls` (the node's, plus the executor's).
    pub fn new(ros: &mut RosNode, decls: Vec<ParamDecl>) -> Result<Self, RosError> {
        Ok(ParamServices {
            node_name: ros.node_name.fully_qualified_name(),
            list: server(ros, "list_parameters", "ListParameters")?,
            get: server(ros, "get_parameters", "GetParameters")?,
            types: server(ros, "get_parameter_types", "GetParameterTypes")?,
            describe: server(ros, "describe_parameters", "DescribeParameters")?,
            set: server(ros, "set_parameters", "SetParameters")?,
            set_atomically: server(ros, "set_parameters_atomically", "SetParametersAtomically")?,
            events: events_writer(ros)
                .map_err(|e| log::warn!("no /parameter_events writer: {e}"))
                .ok(),
            changed: Vec::new(),
            decls,
        })
    }

    /// Registers the request readers with `registry` as tokens `base..base + SERVICES`.
    pub fn register(&mut self, registry: &Registry, base: usize) -> std::io::Result<()> {
        registry.register(&mut self.list, Token(base), Interest::READABLE)?;
        registry.register(&mut self.get, Token(base + 1), Interest::READABLE)?;
        registry.register(&mut self.types, Token(base + 2), Interest::READABLE)?;
        registry.register(&mut self.describe, Token(base + 3), Interest::READABLE)?;
        registry.register(&mut self.set, Token(base + 4), Interest::READABLE)?;
        registry.register(
            &mut self.set_atomically,
            Token(base + 5),
            Interest::READABLE,
        )?;
        Ok(())
    }

    /// The declared parameters with their current values.
    pub fn decls(&self) -> &[ParamDecl] {
        &self.decls
    }

    fn find(&self, name: &str) -> Option<&ParamDecl> {
        self.decls.iter().find(|d| d.name == name)
    }

    /// Checks one change against its declaration, then lets the node decide; `Ok` means the
    /// node applied it (the served value follows).
    fn set_one(&mut self, node: &mut dyn AnyNode, p: &raw::Parameter) -> Result<(), String> {
        let v = from_raw(&p.value)?;
        let d = self
            .find(&p.name)
            .ok_or_else(|| format!("{} is not a parameter of {}", p.name, self.node_name))?;
        d.check(&v)?;
        node.set_parameter(&p.name, &v)?;
        if let Some(d) = self.decls.iter_mut().find(|d| d.name == p.name) {
            d.value = v.clone();
        }
        log::info!("{}: parameter {} set to {v}", self.node_name, p.name);
        self.changed.push(raw::Parameter {
            name: p.name.clone(),
            value: to_raw(&v),
        });
        Ok(())
    }

    /// Publishes the changes of the request just answered as one event, if any.
    fn publish_changes(&mut self, stamp: pendulum_msgs::Time) {
        if self.changed.is_empty() {
            return;
        }
        let event = raw::ParameterEvent {
            stamp: ros2_client::builtin_interfaces::Time::from_nanos(stamp.as_nanos()),
            node: self.node_name.clone(),
            new_parameters: Vec::new(),
            changed_parameters: std::mem::take(&mut self.changed),
            deleted_parameters: Vec::new(),
        };
        if let Some(w) = &self.events {
            if let Err(e) = w.publish(event) {
                log::warn!("{}: /parameter_events: {e:?}", self.node_name);
            }
        }
    }

    /// Answers every pending request (a service's reader is drained: its readiness is
    /// edge-triggered). A request that cannot be decoded or answered is logged and skipped.
    /// The changes a set applies are published on `/parameter_events` stamped `now`.
    pub fn serve(&mut self, node: &mut dyn AnyNode, now: pendulum_msgs::Time) {
        // The node's values as they are now (a handshake, a redesign or a tap changes
        // them); declarations are matched by name, the executor's own (use_sim_time) kept.
        for d in node.parameters() {
            if let Some(mine) = self.decls.iter_mut().find(|m| m.name == d.name) {
                mine.value = d.value;
            }
        }
        let who = self.node_name.clone();
        let warn = |what: &str, e: &dyn std::fmt::Display| log::warn!("{who}: {what}: {e}");
        loop {
            match self.list.receive_request() {
                Ok(Some((id, req))) => {
                    let names = self
                        .decls
                        .iter()
                        .map(|d| d.name.clone())
                        .filter(|n| {
                            req.prefixes.is_empty()
                                || req
                                    .prefixes
                                    .iter()
                                    .any(|p| n == p || n.starts_with(&format!("{p}.")))
                        })
                        .collect();
                    let resp = ListParametersResponse {
                        result: ListParametersResult {
                            names,
                            prefixes: Vec::new(),
                        },
                    };
                    if let Err(e) = self.list.send_response(id, resp) {
                        warn("list_parameters reply", &e);
                    }
                }
                Ok(None) => break,
                Err(e) => warn("list_parameters request", &e),
            }
        }
        loop {
            match self.get.receive_request() {
                Ok(Some((id, req))) => {
                    // An unknown name gets a NOT_SET value, as rclcpp answers.
                    let values = req
                        .names
                        .iter()
                        .map(|n| match self.find(n) {
                            Some(d) => to_raw(&d.value),
                            None => {
                                let mut r = to_raw(&ParamValue::Bool(false));
                                r.ptype = raw::ParameterType::NOT_SET;
                                r
                            }
                        })
                        .collect();
                    if let Err(e) = self.get.send_response(id, GetParametersResponse { values }) {
                        warn("get_parameters reply", &e);
                    }
                }
                Ok(None) => break,
                Err(e) => warn("get_parameters request", &e),
            }
        }
        loop {
            match self.types.receive_request() {
                Ok(Some((id, req))) => {
                    let values = req
                        .names
                        .iter()
                        .map(|n| {
                            self.find(n)
                                .map_or(raw::ParameterType::NOT_SET, |d| type_of(&d.value))
                        })
                        .collect();
                    let resp = GetParameterTypesResponse { values };
                    if let Err(e) = self.types.send_response(id, resp) {
                        warn("get_parameter_types reply", &e);
                    }
                }
                Ok(None) => break,
                Err(e) => warn("get_parameter_types request", &e),
            }
        }
        loop {
            match self.describe.receive_request() {
                Ok(Some((id, req))) => {
                    // Unknown names are left out (rclcpp throws; an empty answer is the
                    // closest a reply can say it).
                    let values = req
                        .names
                        .iter()
                        .filter_map(|n| self.find(n).map(describe))
                        .collect();
                    let resp = DescribeParametersResponse { values };
                    if let Err(e) = self.describe.send_response(id, resp) {
                        warn("describe_parameters reply", &e);
                    }
                }
                Ok(None) => break,
                Err(e) => warn("describe_parameters request", &e),
            }
        }
        loop {
            match self.set.receive_request() {
                Ok(Some((id, req))) => {
                    let results = req
                        .parameter
                        .iter()
                        .map(|p| result(self.set_one(node, p)))
                        .collect();
                    let resp = SetParametersResponse { results };
                    if let Err(e) = self.set.send_response(id, resp) {
                        warn("set_parameters reply", &e);
                    }
                    self.publish_changes(now);
                }
                Ok(None) => break,
                Err(e) => warn("set_parameters request", &e),
            }
        }
        loop {
            match self.set_atomically.receive_request() {
                Ok(Some((id, req))) => {
                    // All or nothing: every change must pass its declaration's checks
                    // before the node sees one; the node then takes them in order and the
                    // first refusal ends the request (earlier ones stay applied: the node
                    // contract has no undo, which the reason says).
                    let checked: Result<(), String> = req.parameter.iter().try_for_each(|p| {
                        let v = from_raw(&p.value)?;
                        self.find(&p.name)
                            .ok_or_else(|| format!("{} is not a parameter", p.name))?
                            .check(&v)
                    });
                    let r = checked.and_then(|()| {
                        for (k, p) in req.parameter.iter().enumerate() {
                            self.set_one(node, p).map_err(|e| {
                                if k == 0 {
                                    e
                                } else {
                                    format!("{e} (the {k} change(s) before it were applied)")
                                }
                            })?;
                        }
                        Ok(())
                    });
                    let resp = SetParametersAtomicallyResponse { result: result(r) };
                    if let Err(e) = self.set_atomically.send_response(id, resp) {
                        warn("set_parameters_atomically reply", &e);
                    }
                    self.publish_changes(now);
                }
                Ok(None) => break,
                Err(e) => warn("set_parameters_atomically request", &e),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_round_trip_through_the_wire_form() {
        for v in [
            ParamValue::Bool(true),
            ParamValue::Integer(-7),
            ParamValue::Double(0.25),
            ParamValue::String("balance".into()),
        ] {
            assert_eq!(from_raw(&to_raw(&v)).unwrap(), v);
        }
        let mut r = to_raw(&ParamValue::Bool(false));
        r.ptype = raw::ParameterType::DOUBLE_ARRAY;
        assert!(from_raw(&r).is_err());
    }

    #[test]
    fn descriptors_carry_description_range_and_read_only() {
        let d = describe(
            &ParamDecl::new("u_max", ParamValue::Double(20.0), "limit [m/s^2]")
                .double_range(0.0, 30.0, 0.0)
                .constraints("only while idle"),
        );
        assert_eq!(d.r#type, raw::ParameterType::DOUBLE);
        assert_eq!(d.description, "limit [m/s^2]");
        assert_eq!(d.additional_constraints, "only while idle");
        assert!(!d.read_only);
        assert_eq!(d.floating_point_range.len(), 1);
        assert_eq!(d.floating_point_range[0].to_value, 30.0);
        assert!(d.integer_range.is_empty());
        let r = describe(
            &ParamDecl::read_only("rate_hz", ParamValue::Integer(1000), "rate")
                .int_range(1, 2000, 0),
        );
        assert!(r.read_only);
        assert_eq!(r.integer_range[0].from_value, 1);
    }
}
