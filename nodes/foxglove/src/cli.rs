//! The live view's command line (feature `cli`): its arguments, the Foxglove WebSocket
//! server (the Foxglove SDK's; its own tokio threads at normal scheduling) and the node they
//! launch.

use std::sync::Arc;

use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer};
use pendulum_runtime::topics;
use pendulum_runtime::Launch;

use crate::{LiveNode, LiveSink};

/// Forwards the rig's topics live to the Foxglove app (Foxglove WebSocket protocol,
/// ros2msg schemas, CDR), so a run can be watched without ROS 2.
#[derive(clap::Args, Debug, Clone)]
pub struct LiveArgs {
    /// Topic namespace.
    #[arg(long, default_value = topics::CART_PENDULUM)]
    pub ns: String,
    /// Address the WebSocket server listens on (localhost only by default).
    #[arg(long, default_value = "127.0.0.1")]
    pub host: String,
    /// Its port (0: any free port, printed at start).
    #[arg(long, default_value_t = 8765)]
    pub port: u16,
}

/// The Foxglove WebSocket server as a [`LiveSink`]: one raw channel per topic in its own
/// context (so that nothing else in the process logs to it).
pub struct FoxgloveSink {
    context: Arc<Context>,
    server: foxglove::WebSocketServerHandle,
    channels: Vec<Arc<RawChannel>>,
}

impl FoxgloveSink {
    /// Starts the server on `host:port`.
    pub fn start(host: &str, port: u16) -> anyhow::Result<Self> {
        let context = Context::new();
        let server = WebSocketServer::new()
            .name("pendulum")
            .bind(host, port)
            .context(&context)
            .start_blocking()
            .map_err(|e| {
                anyhow::anyhow!("cannot start the live view's server on {host}:{port}: {e}")
            })?;
        Ok(Self {
            context,
            server,
            channels: Vec::new(),
        })
    }

    /// The port the server listens on.
    pub fn port(&self) -> u16 {
        self.server.port()
    }
}

impl LiveSink for FoxgloveSink {
    fn add_channel(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema_text: &str,
    ) -> Result<usize, String> {
        let channel = ChannelBuilder::new(topic)
            .message_encoding("cdr")
            .schema(Schema::new(
                schema_name,
                "ros2msg",
                schema_text.as_bytes().to_vec(),
            ))
            .context(&self.context)
            .build_raw()
            .map_err(|e| e.to_string())?;
        self.channels.push(channel);
        Ok(self.channels.len() - 1)
    }

    fn log(&mut self, channel: usize, cdr: &[u8], log_time_ns: u64) {
        if let Some(c) = self.channels.get(channel) {
            c.log_with_meta(
                cdr,
                PartialMetadata {
                    log_time: Some(log_time_ns),
                },
            );
        }
    }

    fn viewers(&self) -> usize {
        self.server.client_count()
    }
}

/// The live-view node of `a`, with its server started.
pub fn launch(a: &LiveArgs) -> anyhow::Result<Launch> {
    let sink = FoxgloveSink::start(&a.host, a.port)?;
    let port = sink.port();
    let node = LiveNode::new(&a.ns, sink)?;
    let n = node.counts().len();
    // Scripts and tests wait for "live view on ws://…" and read the port from it.
    Ok(Launch::new(
        node,
        format!(
            "live view on ws://{}:{port}, {n} topics under /{}",
            a.host,
            topics::RigTopics::new(&a.ns).namespace()
        ),
    ))
}
