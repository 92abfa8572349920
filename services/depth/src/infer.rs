//! The inference half of the depth service: frame in → depth (and labels) out.
//!
//! The seam for adaptation: [`crate::adapt::AdaptHalf::between_frames`] is called before every
//! inference and may swap new refiner weights into the network (`DepthNet::set_refiner_state`);
//! nothing else in this file knows about learning.

use crate::adapt::{AdaptHalf, KeyframeOutcome, Waiting};
use crate::resume::CheckpointFiles;
use crate::schedule::{DemandScheduler, Next};
use anyhow::{Context, Result};
use sol_adapt::labels::FullFrame;
use sol_config::run::RunMode;
use sol_ipc::clock::monotonic_ns;
use sol_ipc::stats::{histogram, SharedHistogram};
use sol_ipc::{topics, DeliveryMode, MsgPublisher, Publisher, Subscriber, TopicOptions};
use sol_messages::depth_histograms::FRAME_TO_DEPTH;
use sol_messages::{
    DepthHeader, FeatureMatch, FrameHeader, KeyframeHeader, LabelKind, LabelsHeader, LossReport,
    PixelFormat,
};
use sol_networks::preprocess::upsample_map;
use sol_networks::{DepthMap, DepthNet, ImageRef, PixelLayout, Segmentation, Segmenter};
use sol_runtime::camera_info::CameraInfoWatch;
use sol_runtime::lockstep::Acker;
use sol_runtime::service::ServiceContext;
use std::collections::VecDeque;
use std::path::PathBuf;
use std::time::Duration;

/// A recent frame kept so that a keyframe announced later can still be segmented (here for
/// `depth.labels_on_keyframes`, or by the learner, which gets a copy).
struct Cached {
    seq: u64,
    time: f64,
    frame: FullFrame,
}

/// A requested frame copied out of shared memory (slots are reused).
struct Requested {
    header: FrameHeader,
    pixels: Vec<u8>,
}

/// Realtime: the SLAM's requests and what to infer next (see [`crate::schedule`]).
struct Demand {
    requests: Subscriber<FrameHeader, u8>,
    waiting: VecDeque<Requested>,
    free: Vec<Requested>,
    seqs: Vec<u64>,
    scheduler: DemandScheduler,
}

/// Requests kept waiting at most (the oldest is dropped beyond).
const WAITING_REQUESTS: usize = 8;
/// How long an idle realtime step waits for a request before it looks at the newest frame.
const REQUEST_WAIT: Duration = Duration::from_millis(15);

/// Ports, networks and reusable buffers of the depth service.
pub struct DepthService {
    net: DepthNet,
    seg: Option<Segmenter>,
    frames: Subscriber<FrameHeader, u8>,
    keyframes: Subscriber<KeyframeHeader, FeatureMatch>,
    depth_pub: Publisher<DepthHeader, f32>,
    labels_pub: Publisher<LabelsHeader, u8>,
    loss_pub: MsgPublisher<LossReport>,
    acker: Option<Acker>,
    latest: bool,
    save_dir: Option<PathBuf>,
    labels_every: u64,
    labels_on_keyframes: bool,
    adapt: Option<AdaptHalf>,
    keep_cache: bool,
    cache: VecDeque<Cached>,
    depth: DepthMap,
    full: Vec<f32>,
    png: Vec<u8>,
    segmentation: Segmentation,
    small_classes: Vec<u8>,
    small_instances: Vec<u8>,
    processed: u64,
    last_seq: Option<u64>,
    demand: Option<Demand>,
    /// Camera publish → depth publish of each inferred frame.
    to_depth: SharedHistogram,
    /// The camera's calibration the learning started with (only when learning).
    camera_info: Option<CameraInfoWatch>,
}

const CACHE_FRAMES: usize = 32;

impl DepthService {
    /// Loads the networks and opens the ports; when learning, waits for the camera's
    /// calibration (`camera/info`, `ipc.camera_info_timeout_ms`). `Ok(None)` when the service
    /// was asked to stop while waiting.
    pub fn new(ctx: &mut ServiceContext) -> Result<Option<Self>> {
        let cfg = ctx.config.clone();
        let cfg = &cfg;
        let models = cfg.depth.models_dir(&cfg.run.shared_dir);
        let net = DepthNet::load(&models, &cfg.depth).context("loading the depth network")?;
        // The learner segments the frames it learns from itself (`sol_adapt::labels`).
        let wants_labels = cfg.depth.labels_every > 0 || cfg.depth.labels_on_keyframes;
        let seg = if wants_labels {
            Some(
                Segmenter::load(&models, &cfg.depth.segmenter, cfg.depth.threads)
                    .context("loading the segmenter")?,
            )
        } else {
            None
        };
        // Only the learning needs the camera (SDD back-projects with its intrinsics).
        let camera_info = if cfg.run.adapt {
            let timeout = Duration::from_millis(cfg.ipc.camera_info_timeout_ms);
            match CameraInfoWatch::wait(ctx, timeout)
                .context("waiting for the camera's calibration")?
            {
                Some(w) => Some(w),
                None => return Ok(None),
            }
        } else {
            None
        };
        let opts = sol_runtime::options::data(cfg);
        let latest = matches!(opts.mode, DeliveryMode::Latest);
        let node = &ctx.node;
        let acker = (cfg.run.mode == RunMode::Lockstep)
            .then(|| Acker::new(node, ctx.kind))
            .transpose()?;
        let save_dir = cfg.run.save_depth.then(|| ctx.out_dir.join("depth"));
        if let Some(d) = &save_dir {
            std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
        }
        let adapt = if let Some(watch) = &camera_info {
            let info = watch.info();
            let camera = info
                .camera()
                .with_context(|| format!("the camera's calibration is not a camera: {info:?}"))?;
            let files = CheckpointFiles::new(&ctx.out_dir, ctx.node.run_id());
            let resume = files.resume_state()?;
            if let Some(r) = &resume {
                net.load_refiners(&files.refiners)
                    .with_context(|| format!("reloading {}", files.refiners.display()))?;
                tracing::warn!(
                    step = r.step,
                    stopped = r.stopped,
                    "resuming: refiners of the earlier instance reloaded"
                );
            }
            Some(AdaptHalf::new(
                cfg,
                &models,
                camera,
                net.input_size(),
                files,
                cfg.run.mode == RunMode::Lockstep,
                resume.as_ref(),
            )?)
        } else {
            None
        };
        let demand = if cfg.run.mode == RunMode::Realtime {
            // --save-depth: every frame the service can take (evaluation), off the SLAM's path:
            // requests still come first. Likewise when the SLAM asks for nothing.
            let spare = if cfg.run.save_depth || !cfg.slam.depth_on_demand {
                1
            } else {
                u64::from(cfg.depth.spare_every_frames)
            };
            Some(Demand {
                requests: node
                    .subscriber(topics::DEPTH_REQUESTS, &sol_runtime::options::requests(cfg))?,
                waiting: VecDeque::with_capacity(WAITING_REQUESTS),
                free: Vec::new(),
                seqs: Vec::with_capacity(WAITING_REQUESTS),
                scheduler: DemandScheduler::new(spare),
            })
        } else {
            None
        };
        Ok(Some(Self {
            camera_info,
            demand,
            frames: node.subscriber(topics::FRAMES, &opts)?,
            keyframes: node.subscriber(topics::KEYFRAMES, &sol_runtime::options::events(cfg))?,
            depth_pub: node.publisher(topics::DEPTH, &opts.with_max_slice_len(640 * 480))?,
            labels_pub: node.publisher(topics::LABELS, &opts.with_max_slice_len(640 * 480))?,
            loss_pub: node.msg_publisher(topics::LOSS, &TopicOptions::control())?,
            net,
            seg,
            acker,
            latest,
            save_dir,
            labels_every: u64::from(cfg.depth.labels_every),
            labels_on_keyframes: cfg.depth.labels_on_keyframes,
            keep_cache: cfg.depth.labels_on_keyframes || adapt.is_some(),
            adapt,
            cache: VecDeque::with_capacity(CACHE_FRAMES),
            depth: DepthMap::default(),
            full: Vec::new(),
            png: Vec::new(),
            segmentation: Segmentation::default(),
            small_classes: Vec::new(),
            small_instances: Vec::new(),
            processed: 0,
            last_seq: None,
            to_depth: histogram(FRAME_TO_DEPTH),
        }))
    }

    /// One iteration: keyframe events, weight swap, then at most one frame.
    pub fn step(&mut self, ctx: &mut ServiceContext) -> Result<()> {
        if let Some(watch) = &mut self.camera_info {
            if let Some(changed) = watch.poll_change()? {
                tracing::warn!(
                    ?changed,
                    learning = ?watch.info(),
                    "the camera's calibration changed mid-run; the learning keeps the one it \
                     started with (restart the run to use the new one)"
                );
                ctx.stats.add("camera_info_changes", 1);
            }
        }
        if self.demand.is_some() {
            // A waiting request goes before the keyframes' segmentation.
            self.step_on_demand(ctx, true)?;
        }
        self.handle_keyframes(ctx)?;
        if let Some(a) = &mut self.adapt {
            if ctx.stop_learning_requested() && !a.stopped() {
                tracing::info!(step = a.applied_step(), "stop learning requested");
                a.stop();
            }
            for r in a.between_frames(&self.net)? {
                self.loss_pub.send(r)?;
            }
            a.count_learner(&mut ctx.stats);
        }
        if self.demand.is_some() {
            return self.step_on_demand(ctx, false);
        }
        let Some(mut frame) = self.frames.recv_timeout(Duration::from_millis(100))? else {
            return Ok(());
        };
        if self.latest {
            while let Some(newer) = self.frames.try_recv()? {
                ctx.stats.add("frames_skipped", 1);
                frame = newer;
            }
        }
        let h = *frame.header();
        if let (Some(a), Some(last)) = (&mut self.acker, self.last_seq) {
            // The camera re-publishes a frame whose acks are late (ipc.lockstep_resend_ms),
            // e.g. while this service waits for learning: acknowledge it again, don't redo it.
            if h.seq <= last {
                drop(frame);
                a.ack(h.seq)?;
                ctx.stats.add("frames_resent_skipped", 1);
                return Ok(());
            }
        }
        let img = image_of(&h, frame.payload());
        self.process(ctx, &h, &img)?;
        self.cache_frame(&h, &img);
        drop(frame);
        if let Some(a) = &mut self.acker {
            a.ack(h.seq)?;
        }
        ctx.set_last_seq(h.seq);
        self.last_seq = Some(h.seq);
        Ok(())
    }

    /// Realtime: a requested frame first, else the newest frame when spare time allows it
    /// (`requests_only`: only a request that waits already, nothing else).
    fn step_on_demand(&mut self, ctx: &mut ServiceContext, requests_only: bool) -> Result<()> {
        let Some(d) = &mut self.demand else {
            return Ok(());
        };
        take_requests(ctx, d, true)?;
        if requests_only && d.waiting.is_empty() {
            return Ok(());
        }
        if d.waiting.is_empty() {
            take_requests(ctx, d, false)?;
        }
        d.seqs.clear();
        d.seqs.extend(d.waiting.iter().map(|r| r.header.seq));
        // The newest camera frame is looked at only when no request waits.
        let frame = if d.waiting.is_empty() {
            let mut newest = self.frames.try_recv()?;
            while let Some(newer) = self.frames.try_recv()? {
                ctx.stats.add("frames_skipped", 1);
                newest = Some(newer);
            }
            newest
        } else {
            None
        };
        let newest = frame.as_ref().map(|f| f.header().seq);
        let next = d.scheduler.next(&d.seqs, newest);
        if let Some(seq) = newest {
            // A frame looked at is finished, inferred or not: the supervisor's end-of-stream
            // wait follows this (it waits for every consumer to reach the last frame).
            let seen = self.last_seq.map_or(seq, |l| l.max(seq));
            self.last_seq = Some(seen);
            ctx.set_last_seq(seen);
        }
        match next {
            Next::Drop(i) => {
                if let Some(r) = d.waiting.remove(i) {
                    d.free.push(r);
                }
                ctx.stats.add("depth_requests_already_inferred", 1);
            }
            Next::Serve(i) => {
                let Some(r) = d.waiting.remove(i) else {
                    return Ok(());
                };
                let img = image_of(&r.header, &r.pixels);
                self.process(ctx, &r.header, &img)?;
                self.cache_frame(&r.header, &img);
                ctx.stats.add("depth_requests_served", 1);
                self.after_inference(ctx, r.header.seq);
                if let Some(d) = &mut self.demand {
                    d.free.push(r);
                }
            }
            Next::Spare => {
                let Some(frame) = frame else {
                    return Ok(());
                };
                let h = *frame.header();
                let img = image_of(&h, frame.payload());
                self.process(ctx, &h, &img)?;
                self.cache_frame(&h, &img);
                drop(frame);
                ctx.stats.add("frames_spare_inferred", 1);
                self.after_inference(ctx, h.seq);
            }
            Next::Idle => {
                if frame.is_some() {
                    ctx.stats.add("frames_not_inferred", 1);
                }
            }
        }
        Ok(())
    }

    fn after_inference(&mut self, ctx: &mut ServiceContext, seq: u64) {
        if let Some(d) = &mut self.demand {
            d.scheduler.done(seq);
        }
        self.mark_seen(ctx, seq);
    }

    /// Realtime: the newest frame handled so far (requests may be older than it).
    fn mark_seen(&mut self, ctx: &mut ServiceContext, seq: u64) {
        let newest = self.last_seq.map_or(seq, |l| l.max(seq));
        self.last_seq = Some(newest);
        ctx.set_last_seq(newest);
    }

    fn process(
        &mut self,
        ctx: &mut ServiceContext,
        h: &FrameHeader,
        img: &ImageRef<'_>,
    ) -> Result<()> {
        let span = sol_trace::span("inference", h.seq);
        span.flow(h.seq);
        self.net.predict_into(img, &mut self.depth)?;
        upsample_map(
            &self.depth.data,
            (self.depth.width, self.depth.height),
            (img.width, img.height),
            &mut self.full,
        );
        if let Some(a) = &mut self.adapt {
            a.inferred(&span);
        }
        drop(span);
        let header = DepthHeader {
            frame_seq: h.seq,
            dataset_time_s: h.dataset_time_s,
            width: h.width,
            height: h.height,
            model_version: self.adapt.as_ref().map_or(0, |a| a.applied_step() as u32),
            ..Default::default()
        };
        let span = sol_trace::span("publish depth", h.seq);
        self.depth_pub.publish_copy(header, &self.full)?;
        drop(span);
        if let Ok(mut hist) = self.to_depth.lock() {
            hist.record(monotonic_ns().saturating_sub(h.publish_ns));
        }
        ctx.stats.add("depth_published", 1);
        if let Some(dir) = &self.save_dir {
            let path = sol_datasets::depth_png_path(dir, h.dataset_time_s);
            sol_datasets::write_depth_png(
                &path,
                h.width,
                h.height,
                &self.full,
                sol_datasets::PRED_DEPTH_SCALE,
                &mut self.png,
            )?;
        }
        let labelled = self.labels_every > 0 && self.processed.is_multiple_of(self.labels_every);
        self.processed += 1;
        if labelled {
            self.segment_and_publish(ctx, h.seq, h.dataset_time_s, img)?;
        }
        if let Some(a) = &mut self.adapt {
            let (nh, nw) = self.net.input_size();
            if labelled {
                downsample_labels(
                    &self.segmentation,
                    (nw, nh),
                    &mut self.small_classes,
                    &mut self.small_instances,
                );
            } else {
                self.small_classes.clear();
                self.small_instances.clear();
            }
            a.keep_frame(
                &self.net,
                h.seq,
                self.net.last_input(),
                &self.depth.data,
                &self.small_classes,
                &self.small_instances,
            );
        }
        Ok(())
    }

    fn segment_and_publish(
        &mut self,
        ctx: &mut ServiceContext,
        seq: u64,
        time: f64,
        img: &ImageRef<'_>,
    ) -> Result<()> {
        let Some(seg) = &mut self.seg else {
            return Ok(());
        };
        let span = sol_trace::span("segmentation", seq);
        seg.segment_into(img, &mut self.segmentation)?;
        drop(span);
        self.publish_labels(ctx, seq, time)
    }

    /// Publishes `self.segmentation` (classes, then instances) for frame `seq`.
    fn publish_labels(&mut self, ctx: &mut ServiceContext, seq: u64, time: f64) -> Result<()> {
        let s = &self.segmentation;
        let mut header = LabelsHeader {
            frame_seq: seq,
            dataset_time_s: time,
            width: s.width as u32,
            height: s.height as u32,
            kind: LabelKind::SemanticClasses,
            ..Default::default()
        };
        self.labels_pub.publish_copy(header, &s.classes)?;
        header.kind = LabelKind::Instances;
        let mut loan = self.labels_pub.loan(s.instance_map.len())?;
        *loan.header_mut() = header;
        let map = &s.instance_map;
        loan.write_from_fn(|i| map[i].min(255) as u8);
        loan.send()?;
        ctx.stats.add("labels_published", 1);
        Ok(())
    }

    /// Segments cached frame `seq` into `self.segmentation`; false when it is not cached or
    /// there is no segmenter. `take` removes it from the cache.
    fn segment_cached(&mut self, seq: u64, take: bool) -> Result<Option<f64>> {
        let (Some(seg), Some(i)) = (&mut self.seg, self.cache.iter().position(|c| c.seq == seq))
        else {
            return Ok(None);
        };
        let c = &self.cache[i];
        let f = &c.frame;
        let img = ImageRef::packed(f.width, f.height, f.layout, &f.pixels);
        let span = sol_trace::span("segmentation", seq);
        seg.segment_into(&img, &mut self.segmentation)?;
        drop(span);
        let time = c.time;
        if take {
            self.cache.remove(i);
        }
        Ok(Some(time))
    }

    /// Gives the adaptation half the labels of frame `seq` if it buffers the frame without
    /// them (segmenting the cached frame); returns whether `self.segmentation` now holds
    /// that frame's labels.
    fn label_for_adapt(&mut self, ctx: &mut ServiceContext, seq: u64) -> Result<bool> {
        let Some(a) = &self.adapt else {
            return Ok(false);
        };
        if !a.has_frame(seq) || a.has_labels(seq) {
            return Ok(false);
        }
        if self.segment_cached(seq, false)?.is_none() {
            ctx.stats.add("adapt_labels_missed", 1);
            return Ok(false);
        }
        let (nh, nw) = self.net.input_size();
        downsample_labels(
            &self.segmentation,
            (nw, nh),
            &mut self.small_classes,
            &mut self.small_instances,
        );
        if let Some(a) = &mut self.adapt {
            a.set_labels(seq, &self.small_classes, &self.small_instances);
            ctx.stats.add("adapt_frames_labelled", 1);
        }
        Ok(true)
    }

    fn handle_keyframes(&mut self, ctx: &mut ServiceContext) -> Result<()> {
        while let Some(kf) = self.keyframes.try_recv()? {
            // Up to 8 queued keyframes, each segmented: one unit of progress each, so the
            // supervisor's watchdog sees the loop moving.
            ctx.mark_progress();
            let h = *kf.header();
            let span = sol_trace::span("keyframe event", h.keyframe_seq);
            span.flow(h.keyframe_seq);
            if let Some(d) = &self.demand {
                // Depth on demand: the SLAM makes keyframes only from frames inferred here.
                let counter = if d.scheduler.inferred(h.keyframe_seq) {
                    "keyframes_depth_inferred"
                } else {
                    "keyframes_depth_missing"
                };
                ctx.stats.add(counter, 1);
            }
            // The gate and the learner's queue decide first. The learner segments the pair's
            // frames itself (`sol_adapt::labels`); only labels published here
            // (`depth.labels_on_keyframes`) are made on this thread, and then handed to the
            // learner too.
            let verdict = self.adapt.as_mut().map(|a| a.admit(&h, kf.payload()));
            let learn = matches!(verdict, Some(None));
            if self.labels_on_keyframes {
                let kf_segmented = learn && self.label_for_adapt(ctx, h.keyframe_seq)?;
                if kf_segmented {
                    self.publish_labels(ctx, h.keyframe_seq, h.keyframe_time_s)?;
                } else if let Some(time) = self.segment_cached(h.keyframe_seq, true)? {
                    self.publish_labels(ctx, h.keyframe_seq, time)?;
                } else {
                    ctx.stats.add("keyframe_labels_missed", 1);
                }
                if learn {
                    self.label_for_adapt(ctx, h.neighbour_seq)?;
                }
            }
            if let Some(a) = &mut self.adapt {
                let loss_pub = &mut self.loss_pub;
                let mut keep_alive = |reports: &[LossReport]| {
                    for r in reports {
                        if let Err(e) = loss_pub.send(*r) {
                            tracing::warn!(error = %e, "loss report not sent");
                        }
                    }
                    if !ctx.running() {
                        Waiting::Shutdown
                    } else if ctx.stop_learning_requested() {
                        Waiting::StopLearning
                    } else {
                        Waiting::Continue
                    }
                };
                let cache = &self.cache;
                let full = |seq: u64| full_frame(cache, seq);
                let outcome = match verdict {
                    Some(Some(refused)) => refused,
                    _ => a.on_keyframe(&h, kf.payload(), &full, &mut keep_alive),
                };
                count_outcome(ctx, outcome);
            }
            drop(span);
        }
        Ok(())
    }

    fn cache_frame(&mut self, h: &FrameHeader, img: &ImageRef<'_>) {
        if !self.keep_cache {
            return;
        }
        let mut c = if self.cache.len() == CACHE_FRAMES {
            self.cache.pop_front().unwrap_or_else(empty_cached)
        } else {
            empty_cached()
        };
        let ch = img.channels();
        let f = &mut c.frame;
        f.pixels.clear();
        for y in 0..img.height {
            f.pixels
                .extend_from_slice(&img.data[y * img.stride..y * img.stride + img.width * ch]);
        }
        (f.width, f.height, f.layout) = (img.width, img.height, img.layout);
        (c.seq, c.time) = (h.seq, h.dataset_time_s);
        self.cache.push_back(c);
    }

    /// Stops learning (checkpointing the refiners) and writes the final counters.
    pub fn finish(&mut self, ctx: &mut ServiceContext) -> Result<()> {
        if let Some(a) = &mut self.adapt {
            a.stop();
            for r in a.between_frames(&self.net)? {
                self.loss_pub.send(r)?;
            }
            a.count_learner(&mut ctx.stats);
        }
        ctx.stats.add("frames_processed", self.processed);
        Ok(())
    }
}

/// Counts what became of a keyframe event: `adapt_gate_passed` / `adapt_gate_<reason>` (the
/// supervision gate's verdict), `adapt_pairs_submitted` (handed to the learner), and
/// `keyframes_not_learned` for every event that did not reach the learner (gated, frames no
/// longer buffered, learner busy or stopped). The supervisor copies these counters into
/// `report.json`'s `learning.gate`.
fn count_outcome(ctx: &mut ServiceContext, outcome: KeyframeOutcome) {
    match outcome {
        KeyframeOutcome::Gated(reason) => {
            ctx.stats.add(&format!("adapt_gate_{}", reason.name()), 1);
        }
        KeyframeOutcome::Stopped => {}
        KeyframeOutcome::Submitted | KeyframeOutcome::NotBuffered | KeyframeOutcome::Busy => {
            ctx.stats.add("adapt_gate_passed", 1);
        }
    }
    if outcome == KeyframeOutcome::Submitted {
        ctx.stats.add("adapt_pairs_submitted", 1);
    }
    if outcome != KeyframeOutcome::Submitted {
        ctx.stats.add("keyframes_not_learned", 1);
    }
}

/// Copies the waiting requests into `d.waiting` (`poll`: without waiting; otherwise waits up
/// to [`REQUEST_WAIT`] for the first).
fn take_requests(ctx: &mut ServiceContext, d: &mut Demand, poll: bool) -> Result<()> {
    let mut got = false;
    loop {
        let r = if poll || got {
            d.requests.try_recv()?
        } else {
            d.requests.recv_timeout(REQUEST_WAIT)?
        };
        let Some(r) = r else {
            return Ok(());
        };
        got = true;
        ctx.stats.add("depth_requests_received", 1);
        let mut slot = if d.waiting.len() == WAITING_REQUESTS {
            ctx.stats.add("depth_requests_dropped", 1);
            d.waiting.pop_front()
        } else {
            d.free.pop()
        }
        .unwrap_or(Requested {
            header: FrameHeader::default(),
            pixels: Vec::new(),
        });
        slot.header = *r.header();
        slot.pixels.clear();
        slot.pixels.extend_from_slice(r.payload());
        d.waiting.push_back(slot);
    }
}

/// The network's view of a frame's pixels, described by its header.
fn image_of<'a>(h: &FrameHeader, data: &'a [u8]) -> ImageRef<'a> {
    ImageRef {
        width: h.width as usize,
        height: h.height as usize,
        stride: h.stride as usize,
        layout: layout_of(h.format),
        data,
    }
}

fn layout_of(f: PixelFormat) -> PixelLayout {
    match f {
        PixelFormat::Rgb8 => PixelLayout::Rgb8,
        PixelFormat::Gray8 => PixelLayout::Gray8,
    }
}

/// Cached frame `seq` as an owned full-resolution frame (for the learner to segment).
fn full_frame(cache: &VecDeque<Cached>, seq: u64) -> Option<FullFrame> {
    cache.iter().find(|c| c.seq == seq).map(|c| c.frame.clone())
}

fn empty_cached() -> Cached {
    Cached {
        seq: 0,
        time: 0.0,
        frame: FullFrame {
            width: 0,
            height: 0,
            layout: PixelLayout::Gray8,
            pixels: Vec::new(),
        },
    }
}

/// Nearest-neighbour labels at the network resolution (what the adaptation keeps).
pub(crate) fn downsample_labels(
    s: &Segmentation,
    (w, h): (usize, usize),
    classes: &mut Vec<u8>,
    instances: &mut Vec<u8>,
) {
    classes.clear();
    instances.clear();
    for y in 0..h {
        let sy = ((y as f64 + 0.5) * s.height as f64 / h as f64) as usize;
        for x in 0..w {
            let sx = ((x as f64 + 0.5) * s.width as f64 / w as f64) as usize;
            let i = sy.min(s.height - 1) * s.width + sx.min(s.width - 1);
            classes.push(s.classes[i]);
            instances.push(s.instance_map[i].min(255) as u8);
        }
    }
}
