//! What the viewer sends, live or from a recorded episode: every recorded topic on a Foxglove
//! channel of its own, with the episodes' protobuf schemas (the same topic names, schema names
//! and FileDescriptorSet as the logger's MCAP files, so one layout shows both), thinned to
//! `view.rates_hz` by the frames' own stamps; and the 3D scene ([`crate::scene`]) built from
//! the newest frames. Frames are only encoded when a client (or a file) listens.

use crate::scene::{Moment, SceneBuilder};
use foxglove::messages::{FrameTransforms, SceneUpdate};
use foxglove::{
    Channel, ChannelBuilder, Context, FoxgloveError, PartialMetadata, RawChannel, Schema,
};
use logger::episode::{Channel as Topic, Recordable};
use logger::frame_encoding::{DESCRIPTOR_SET, PACKAGE};
use shared::config::{Config, ViewRates};
use shared::frames::{
    ControlState, DeviceSample, Health, PolicyChunk, PolicyCommand, SimTruth, TorqueCommand,
};
use std::sync::Arc;

/// The topic of the scene's `SceneUpdate`s.
pub const SCENE_TOPIC: &str = "bilateral/view/scene";
/// The topic of the scene's frame transforms.
pub const TRANSFORMS_TOPIC: &str = "bilateral/view/transforms";
/// How often the parts of the scene that do not move are sent again, for clients that
/// connected since (ns).
const FIXED_EVERY_NS: u64 = 1_000_000_000;

/// Lets through at most one frame per `every` ns of the frames' own time; 0 lets all through.
/// A stamp going back (a restarted publisher) starts again.
#[derive(Debug, Clone, Copy)]
pub struct Thinning {
    every: u64,
    next: Option<u64>,
}

impl Thinning {
    /// At most `hz` frames a second (0: every frame).
    pub fn new(hz: f64) -> Self {
        let every = if hz > 0.0 {
            (1e9 / hz).round() as u64
        } else {
            0
        };
        Self { every, next: None }
    }

    /// Whether the frame stamped `ns` goes out.
    pub fn admit(&mut self, ns: u64) -> bool {
        match self.next {
            Some(next) if ns < next && ns + self.every >= next => false,
            _ => {
                self.next = Some(ns + self.every);
                true
            }
        }
    }
}

/// Messages sent per channel.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Sent {
    /// Frames forwarded per recorded topic, in [`Topic::ALL`]'s order.
    pub frames: [u64; Topic::COUNT],
    /// Scene updates (moving parts) sent.
    pub scenes: u64,
}

/// The viewer's channels and scene.
pub struct Feed {
    channels: Vec<Arc<RawChannel>>,
    thinning: [Thinning; Topic::COUNT],
    scene_channel: Channel<SceneUpdate>,
    transforms_channel: Channel<FrameTransforms>,
    scene: SceneBuilder,
    scene_thinning: Thinning,
    fixed_next: Option<u64>,
    moment: Moment,
    buf: Vec<u8>,
    /// What was sent.
    pub sent: Sent,
}

impl std::fmt::Debug for Feed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Feed").field("sent", &self.sent).finish()
    }
}

fn rate_of(rates: &ViewRates, topic: Topic) -> f64 {
    match topic {
        Topic::DeviceSample => rates.device_sample,
        Topic::SimTruth => rates.sim_truth,
        Topic::TorqueCommand => rates.torque_command,
        Topic::ControlState => rates.control_state,
        // A chunked policy's chunks come at its period, as single commands do at theirs.
        Topic::PolicyCommand | Topic::PolicyChunk => rates.policy_command,
        Topic::Health => rates.health,
    }
}

impl Feed {
    /// The channels on `ctx`, thinned to `rates`, the scene of the lab `config` describes.
    pub fn new(
        ctx: &Arc<Context>,
        config: &Config,
        rates: &ViewRates,
    ) -> Result<Self, FoxgloveError> {
        let mut channels = Vec::new();
        for topic in Topic::ALL {
            channels.push(
                ChannelBuilder::new(topic.topic())
                    .context(ctx)
                    .message_encoding("protobuf")
                    .schema(Schema::new(
                        format!("{PACKAGE}.{}", topic.message_name()),
                        "protobuf",
                        DESCRIPTOR_SET,
                    ))
                    .build_raw()?,
            );
        }
        Ok(Self {
            channels,
            thinning: Topic::ALL.map(|t| Thinning::new(rate_of(rates, t))),
            scene_channel: ChannelBuilder::new(SCENE_TOPIC).context(ctx).build(),
            transforms_channel: ChannelBuilder::new(TRANSFORMS_TOPIC).context(ctx).build(),
            scene: SceneBuilder::new(
                &config.simulator.kinematics,
                &config.simulator.world,
                &config.view,
            ),
            scene_thinning: Thinning::new(rates.scene),
            fixed_next: None,
            moment: Moment::default(),
            buf: Vec::with_capacity(1024),
            sent: Sent::default(),
        })
    }

    fn forward<T: Recordable>(&mut self, frame: &T) {
        let i = T::CHANNEL as usize;
        let ns = frame.stamp_ns();
        if !self.thinning[i].admit(ns) {
            return;
        }
        let channel = &self.channels[i];
        if channel.has_sinks() {
            self.buf.clear();
            frame.encode_into(&mut self.buf);
            channel.log_with_meta(&self.buf, PartialMetadata::with_log_time(ns));
        }
        self.sent.frames[i] += 1;
    }

    /// A device sample: forwarded, and the arms' angles for the scene.
    pub fn device_sample(&mut self, f: &DeviceSample) {
        self.forward(f);
        self.moment.master_angle = Some(f.master_angle);
        self.moment.slave_angle = Some(f.slave_angle);
        self.scene_due(f.header.stamp_ns);
    }

    /// The simulator's ground truth: forwarded, and the pencil trace and true contact force.
    pub fn sim_truth(&mut self, f: &SimTruth) {
        self.forward(f);
        self.scene.trace.add(f.pencil_tip, f.pencil_on_paper != 0);
        self.moment.true_contact_force = Some(f.contact_force);
    }

    /// A torque command: forwarded.
    pub fn torque_command(&mut self, f: &TorqueCommand) {
        self.forward(f);
    }

    /// A control state: forwarded, and the slave's estimated reaction torque for the scene.
    pub fn control_state(&mut self, f: &ControlState) {
        self.forward(f);
        self.moment.slave_reaction_torque = Some(f.slave.reaction_torque);
    }

    /// A policy command: forwarded.
    pub fn policy_command(&mut self, f: &PolicyCommand) {
        self.forward(f);
    }

    /// A chunk of a chunked policy (model 3): forwarded.
    pub fn policy_chunk(&mut self, f: &PolicyChunk) {
        self.forward(f);
    }

    /// A health frame: forwarded.
    pub fn health(&mut self, f: &Health) {
        self.forward(f);
    }

    /// Sends the scene if it is due at `ns` (the newest device sample's stamp).
    fn scene_due(&mut self, ns: u64) {
        if self
            .fixed_next
            .is_none_or(|next| ns >= next || ns + FIXED_EVERY_NS < next)
        {
            self.fixed_next = Some(ns + FIXED_EVERY_NS);
            if self.scene_channel.has_sinks() {
                self.scene_channel
                    .log_with_meta(&self.scene.fixed(ns), PartialMetadata::with_log_time(ns));
            }
        }
        if self.scene_thinning.admit(ns) {
            self.send_moving(ns);
        }
    }

    /// Sends the moving parts of the scene and the transforms at `ns` (built only for a
    /// channel somebody listens to).
    fn send_moving(&mut self, ns: u64) {
        let meta = PartialMetadata::with_log_time(ns);
        if self.scene_channel.has_sinks() {
            self.scene_channel
                .log_with_meta(&self.scene.moving(&self.moment, ns), meta);
        }
        if self.transforms_channel.has_sinks() {
            self.transforms_channel
                .log_with_meta(&self.scene.transforms(&self.moment, ns), meta);
        }
        self.sent.scenes += 1;
    }

    /// Sends the scene as it is at `ns`, due or not (the end of a recorded episode: the whole
    /// line drawn).
    pub fn final_scene(&mut self, ns: u64) {
        self.send_moving(ns);
    }

    /// The scene's builder (its trace).
    pub fn scene(&self) -> &SceneBuilder {
        &self.scene
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thinning_keeps_one_frame_per_period_of_their_own_time() {
        let mut t = Thinning::new(100.0);
        let admitted = (0..1000u64).filter(|i| t.admit(i * 1_000_000)).count();
        assert_eq!(admitted, 100);
        // A publisher that restarts with older stamps is let through at once.
        assert!(t.admit(5));
        let mut all = Thinning::new(0.0);
        assert!((0..10).all(|i| all.admit(i)));
    }
}
