//! `fluoreg simulate --motion`: a sequence per view of a CT that moves by a known motion,
//! with each frame's true pose (truth.jsonl) and a case file that `fluoreg track` follows.

use std::path::PathBuf;

use anyhow::Result;
use fluoreg::{
    find_exclusions, CArm, Camera, DrrValue, Image2, IntensityModel, Placement, RayMarcher,
    SequenceMotion, Volume, XraySettings, XraySimulator,
};
use rand::SeedableRng;

use crate::simulate::{case_text, write_image, SimulateArgs, ViewAngles, WrittenView};

/// How the images are made: simulated radiographs, or with `--drr-noise` DRRs.
pub(crate) enum Imager {
    Radiograph(Box<XraySimulator>),
    Drr {
        renderer: Box<RayMarcher>,
        noise: f64,
    },
}

impl Imager {
    /// The imager the flags ask for, and the model of its images.
    pub(crate) fn new(
        args: &SimulateArgs,
        settings: &XraySettings,
        volume: &Volume<f32>,
    ) -> Result<(Imager, IntensityModel)> {
        Ok(match args.drr_noise {
            Some(noise) => (
                Imager::Drr {
                    renderer: Box::new(RayMarcher::new(volume, None)?),
                    noise,
                },
                IntensityModel::LineIntegral,
            ),
            None => (
                Imager::Radiograph(Box::new(XraySimulator::new(
                    volume,
                    args.mu_water,
                    settings,
                )?)),
                settings.output,
            ),
        })
    }

    /// One image, and for a radiograph the collimated field (the pixels the beam reaches).
    pub(crate) fn image_and_field(
        &self,
        camera: &Camera,
        world_from_ct: &nalgebra::Isometry3<f64>,
        rng: &mut rand_chacha::ChaCha8Rng,
    ) -> (Image2<f32>, Option<Image2<bool>>) {
        match self {
            Imager::Radiograph(s) => {
                let x = s.simulate(camera, world_from_ct, rng);
                (x.image, Some(x.field))
            }
            Imager::Drr { .. } => (self.image(camera, world_from_ct, rng), None),
        }
    }

    fn image(
        &self,
        camera: &Camera,
        world_from_ct: &nalgebra::Isometry3<f64>,
        rng: &mut rand_chacha::ChaCha8Rng,
    ) -> Image2<f32> {
        match self {
            Imager::Radiograph(s) => s.simulate(camera, world_from_ct, rng).image,
            Imager::Drr { renderer, noise } => {
                let mut drr = fluoreg::render(
                    renderer.as_ref(),
                    camera,
                    world_from_ct,
                    DrrValue::LineIntegral,
                );
                fluoreg::eval::add_uniform_noise(&mut drr, *noise, rng);
                drr
            }
        }
    }
}

/// The user's parameters of frame `k`: `truth` moved by the motion at `k / fps`.
fn frame_params(truth: [f64; 6], motion: &SequenceMotion, time_s: f64) -> [f64; 6] {
    let shift = motion.translation_mm(time_s);
    let mut p = truth;
    for i in 0..3 {
        p[i] += shift[i];
    }
    p
}

/// What the frames are made of.
struct Sequence<'a> {
    args: &'a SimulateArgs,
    imager: &'a Imager,
    model: IntensityModel,
    motion: &'a SequenceMotion,
    truth: [f64; 6],
    placement: Placement,
}

impl Sequence<'_> {
    /// Write every frame of every view (OUT/VIEW/frame_NNNN), a mask of each view's first
    /// radiograph; return the truth lines and the masks written.
    fn write_frames(&self, views: &[ViewAngles]) -> Result<(String, Vec<Option<PathBuf>>)> {
        let args = self.args;
        let cameras = views
            .iter()
            .map(|v| {
                CArm::new(
                    args.sid_mm,
                    args.sdd_mm,
                    args.detector_px,
                    args.detector_px,
                    args.pixel_mm,
                )
                .with_angles(v.primary_deg, v.secondary_deg)
                .camera()
            })
            .collect::<fluoreg::Result<Vec<_>>>()?;
        // The view folders are made in the output set's staging folder as frames are written.
        let dirs: Vec<PathBuf> = views.iter().map(|v| args.out.join(&v.name)).collect();
        let placement = self.placement;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(args.seed);
        let digits = args.frames.to_string().len().max(4);
        let bar = indicatif::ProgressBar::new(args.frames as u64).with_style(
            indicatif::ProgressStyle::with_template(
                "simulating {pos}/{len} frames {wide_bar} {eta}",
            )
            .expect("a valid template"),
        );
        let mut truth_lines = String::new();
        let mut masks: Vec<Option<PathBuf>> = vec![None; views.len()];
        for k in 0..args.frames {
            crate::signals::check()?;
            let time_s = k as f64 / args.fps;
            let params = frame_params(self.truth, self.motion, time_s);
            let world_from_ct = placement.pose(params).world_from_ct();
            for (v, (camera, dir)) in cameras.iter().zip(&dirs).enumerate() {
                let image = self.imager.image(camera, &world_from_ct, &mut rng);
                write_image(dir, &format!("frame_{k:0digits$}"), &image, self.model)?;
                if k == 0 && args.drr_noise.is_none() {
                    let found = find_exclusions(&image).mask;
                    let path = args.out.join(format!("{}_mask.png", views[v].name));
                    let pixels = found
                        .data
                        .iter()
                        .map(|&b| if b { 255 } else { 0 })
                        .collect();
                    fluoreg_io::write_png_gray(
                        &path,
                        &Image2::new(found.width, found.height, pixels)?,
                    )?;
                    masks[v] = Some(path);
                }
            }
            truth_lines.push_str(&format!(
                "{{\"frame\":{k},\"time_s\":{time_s:?},\"translation_mm\":[{:?},{:?},{:?}],\"rotation_deg\":[{:?},{:?},{:?}]}}\n",
                params[0], params[1], params[2], params[3], params[4], params[5]
            ));
            bar.inc(1);
        }
        bar.finish_and_clear();
        Ok((truth_lines, masks))
    }
}

/// Write the sequences, their truth and the case file.
pub fn run(
    args: &SimulateArgs,
    settings: &XraySettings,
    volume: &Volume<f32>,
    views: &[ViewAngles],
    motion: &SequenceMotion,
    truth: [f64; 6],
    start: [f64; 6],
) -> Result<()> {
    let (imager, model) = Imager::new(args, settings, volume)?;
    let sequence = Sequence {
        args,
        imager: &imager,
        model,
        motion,
        truth,
        placement: Placement::new(&volume.grid, true),
    };
    let (truth_lines, masks) = sequence.write_frames(views)?;
    let truth_path = args.out.join("truth.jsonl");
    fluoreg_io::atomic_write(&truth_path, |w| {
        std::io::Write::write_all(w, truth_lines.as_bytes())
    })?;
    let written: Vec<WrittenView> = views
        .iter()
        .zip(views.iter().map(|v| args.out.join(&v.name)))
        .zip(masks)
        .map(|((v, dir), mask)| WrittenView {
            angles: ViewAngles {
                name: v.name.clone(),
                primary_deg: v.primary_deg,
                secondary_deg: v.secondary_deg,
            },
            image: dir,
            mask,
        })
        .collect();
    let case = args.out.join("case.toml");
    let text = case_text(
        args,
        settings,
        &written,
        truth,
        start,
        model,
        Some(args.fps),
    );
    fluoreg_io::atomic_write(&case, |w| std::io::Write::write_all(w, text.as_bytes()))?;
    say!(
        "wrote {} frames of {} view(s) ({model}) at {} fps, their truth {} and {}; follow it with \
         `fluoreg track {} --out track`",
        args.frames,
        views.len(),
        args.fps,
        truth_path.display(),
        case.display(),
        case.display()
    );
    Ok(())
}
