//! Every message type the node set exchanges, as one enum, so that executors can route,
//! hand over in process (by reference, no serialisation) and create typed DDS endpoints from a
//! node's declared [`MsgKind`]s.

use pendulum_msgs::RosMessage;

/// Calls `$m!` with the list of `variant => type [stored as]` of every message kind: the one
/// place that lists them (the DDS executor expands it into its typed endpoints). A plan is
/// stored boxed, so that the frequent messages are not moved at a plan's size.
#[macro_export]
macro_rules! for_each_message_kind {
    ($m:ident) => {
        $m! {
            RcpSample => pendulum_msgs::RcpSample [pendulum_msgs::RcpSample],
            RcpCommand => pendulum_msgs::RcpCommand [pendulum_msgs::RcpCommand],
            JointState => pendulum_msgs::JointState [pendulum_msgs::JointState],
            Clock => pendulum_msgs::Clock [pendulum_msgs::Clock],
            Diagnostics => pendulum_msgs::DiagnosticArray [pendulum_msgs::DiagnosticArray],
            Plan => pendulum_msgs::Plan [Box<pendulum_msgs::Plan>],
            ControllerStatus => pendulum_msgs::ControllerStatus [pendulum_msgs::ControllerStatus],
            String => pendulum_msgs::StringMsg [pendulum_msgs::StringMsg],
            Tf => pendulum_msgs::TfMessage [pendulum_msgs::TfMessage],
        }
    };
}

/// How a payload of type `T` is stored in a [`Message`]: as itself or boxed.
pub trait Stored<T>: Sized {
    /// Stores `x`.
    fn wrap(x: T) -> Self;
    /// The payload.
    fn inner(&self) -> &T;
    /// The payload, unwrapped.
    fn into_inner(self) -> T;
}

impl<T> Stored<T> for T {
    fn wrap(x: T) -> Self {
        x
    }
    fn inner(&self) -> &T {
        self
    }
    fn into_inner(self) -> T {
        self
    }
}

impl<T> Stored<T> for Box<T> {
    fn wrap(x: T) -> Self {
        Box::new(x)
    }
    fn inner(&self) -> &T {
        self
    }
    fn into_inner(self) -> T {
        *self
    }
}

macro_rules! define_messages {
    ($($v:ident => $t:ty [$s:ty]),* $(,)?) => {
        /// One message of any kind the nodes exchange.
        #[derive(Debug, Clone, PartialEq)]
        pub enum Message {
            $(
                #[doc = concat!("`", stringify!($t), "`.")]
                $v($s),
            )*
        }

        /// The kind (ROS type) of a [`Message`].
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum MsgKind {
            $(
                #[doc = concat!("`", stringify!($t), "`.")]
                $v,
            )*
        }

        impl Message {
            /// Its kind.
            pub fn kind(&self) -> MsgKind {
                match self {
                    $(Message::$v(_) => MsgKind::$v,)*
                }
            }

            /// Its CDR form with the encapsulation header, as on the wire and in MCAP files.
            pub fn to_cdr(&self) -> Result<Vec<u8>, pendulum_msgs::CdrError> {
                match self {
                    $(Message::$v(m) => pendulum_msgs::to_cdr(<$s as Stored<$t>>::inner(m)),)*
                }
            }
        }

        impl MsgKind {
            /// The ROS type name, e.g. `sensor_msgs/msg/JointState`.
            pub fn type_name(self) -> String {
                match self {
                    $(MsgKind::$v => <$t as RosMessage>::type_name(),)*
                }
            }

            /// The message definition.
            pub fn def(self) -> &'static pendulum_msgs::MsgDef {
                match self {
                    $(MsgKind::$v => <$t as RosMessage>::DEF,)*
                }
            }
        }

        $(
            impl Payload for $t {
                const KIND: MsgKind = MsgKind::$v;
                fn into_message(self) -> Message {
                    Message::$v(<$s as Stored<$t>>::wrap(self))
                }
                fn peek(m: &Message) -> Option<&Self> {
                    match m {
                        Message::$v(x) => Some(<$s as Stored<$t>>::inner(x)),
                        #[allow(unreachable_patterns)]
                        _ => None,
                    }
                }
                fn from_message(m: Message) -> Option<Self> {
                    match m {
                        Message::$v(x) => Some(<$s as Stored<$t>>::into_inner(x)),
                        #[allow(unreachable_patterns)]
                        _ => None,
                    }
                }
            }

            impl From<$t> for Message {
                fn from(x: $t) -> Message {
                    x.into_message()
                }
            }
        )*
    };
}

/// A ROS message type that is one of the [`Message`] kinds.
pub trait Payload: RosMessage {
    /// Its kind.
    const KIND: MsgKind;
    /// Wrapped.
    fn into_message(self) -> Message;
    /// The payload of `m` if it is of this kind.
    fn peek(m: &Message) -> Option<&Self>;
    /// Unwrapped, if of this kind.
    fn from_message(m: Message) -> Option<Self>;
}

for_each_message_kind!(define_messages);

impl Message {
    /// The payload as `T`, if the message is of that kind.
    pub fn get<T: Payload>(&self) -> Option<&T> {
        T::peek(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pendulum_msgs::{Clock, RcpSample};

    #[test]
    fn kinds_round_trip_and_name_their_ros_types() {
        let m: Message = Clock::default().into();
        assert_eq!(m.kind(), MsgKind::Clock);
        assert!(m.get::<Clock>().is_some());
        assert!(m.get::<RcpSample>().is_none());
        assert_eq!(
            MsgKind::JointState.type_name(),
            "sensor_msgs/msg/JointState"
        );
        assert_eq!(MsgKind::String.type_name(), "std_msgs/msg/String");
        assert_eq!(MsgKind::Tf.type_name(), "tf2_msgs/msg/TFMessage");
        assert_eq!(Clock::from_message(m), Some(Clock::default()));
        // The frequent messages set the size, not a plan.
        assert!(std::mem::size_of::<Message>() <= std::mem::size_of::<RcpSample>() + 8);
        let p: Message = pendulum_msgs::Plan::default().into();
        assert!(p.get::<pendulum_msgs::Plan>().is_some());
    }
}
