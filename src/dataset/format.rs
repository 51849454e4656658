//! The on-disk format: file names, the two JSON documents, PNG coding and the JSON
//! layout. See `docs/dataset-format.md` for the specification.

use std::io::Write;
use std::path::{Path, PathBuf};

use image::{DynamicImage, ImageBuffer, ImageFormat, Luma, Rgb};
use roamflow_world::{CameraConfig, Pose2, SceneFamily};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use super::collect::CollectConfig;
use super::error::DatasetError;

/// The format version this build writes and reads.
pub const FORMAT_VERSION: u32 = 1;

/// The `created_by` value of datasets written by [`collect`](super::collect()).
pub const CREATED_BY: &str = "roamflow collect";

/// Name of the index file at the root of a dataset.
pub const INDEX_FILE: &str = "dataset.json";
/// Name of the per-trajectory metadata file.
pub const META_FILE: &str = "meta.json";
/// Folder of the scene files.
pub const SCENES_DIR: &str = "scenes";
/// Folder of a trajectory's colour frames.
pub const RGB_DIR: &str = "rgb";
/// Folder of a trajectory's depth frames.
pub const DEPTH_DIR: &str = "depth";

/// Depth PNG units per metre (millimetres).
pub const DEPTH_SCALE: f32 = 1000.0;

/// `dataset.json`: what was collected and how.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DatasetInfo {
    /// [`FORMAT_VERSION`] when written.
    pub format_version: u32,
    /// The writer, [`CREATED_BY`] for collected datasets.
    pub created_by: String,
    /// The configuration of the collection (without `threads` and `progress`, which do
    /// not change the data).
    pub config: CollectConfig,
    /// Trajectory folder names in order: scene order, then episode.
    pub trajectories: Vec<String>,
    /// Scene names (files `scenes/<name>.json`) in collection order.
    pub scenes: Vec<String>,
    /// Total number of frames over all trajectories.
    pub frames: usize,
}

/// `<trajectory>/meta.json`: one expert demonstration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryMeta {
    /// [`FORMAT_VERSION`] when written.
    pub format_version: u32,
    /// Name of the scene, as listed in `dataset.json`.
    pub scene: String,
    /// Scene family.
    pub family: SceneFamily,
    /// Generator seed of the scene.
    pub scene_seed: u64,
    /// The camera that rendered the frames.
    pub camera: CameraConfig,
    /// Control period in seconds; frame `k` is at time `k * dt`.
    pub dt: f32,
    /// The episode's start pose (equal to `poses[0]`).
    pub start: Pose2,
    /// The episode's goal pose (the final pose is within the expert's tolerance of it).
    pub goal: Pose2,
    /// Shortest-path distance from start to goal in metres.
    pub geodesic_distance: f32,
    /// Metres the expert plan travels.
    pub length: f32,
    /// `[x, y, yaw]` of every frame (metres, radians).
    pub poses: Vec<[f32; 3]>,
    /// Seconds of every frame, `k * dt`.
    pub timestamps: Vec<f64>,
    /// `[v, ω]` (m/s, rad/s) applied between frame `k` and `k + 1`; one fewer than poses.
    pub commands: Vec<[f32; 2]>,
    /// Number of frames (equal to the number of poses).
    pub frames: usize,
}

/// Scene name: family and seed, e.g. `apartment_000123`.
pub fn scene_name(family: SceneFamily, seed: u64) -> String {
    format!("{}_{seed:06}", family.name())
}

/// Trajectory name: scene name and the episode's index within the scene.
pub fn trajectory_name(scene: &str, episode: usize) -> String {
    format!("{scene}_{episode:02}")
}

/// Frame file name, e.g. `00042.png`.
pub fn frame_file(k: usize) -> String {
    format!("{k:05}.png")
}

/// Path of a scene file below the dataset root.
pub fn scene_path(root: &Path, scene: &str) -> PathBuf {
    root.join(SCENES_DIR).join(format!("{scene}.json"))
}

/// Reads a versioned JSON file: the version is checked before the body, so a file from
/// another version says so instead of failing on a field this build does not know.
pub(crate) fn read_versioned<T: DeserializeOwned>(path: &Path) -> Result<T, DatasetError> {
    let text = std::fs::read_to_string(path).map_err(|e| DatasetError::io(path, e))?;
    #[derive(Deserialize)]
    struct Version {
        format_version: Option<u32>,
    }
    let json = |source| DatasetError::Json {
        path: path.to_path_buf(),
        source,
    };
    let version: Version = serde_json::from_str(&text).map_err(json)?;
    match version.format_version {
        Some(FORMAT_VERSION) => {}
        Some(found) => {
            return Err(DatasetError::UnsupportedVersion {
                path: path.to_path_buf(),
                found,
                supported: FORMAT_VERSION,
            });
        }
        None => {
            return Err(DatasetError::Invalid {
                path: path.to_path_buf(),
                reason: "`format_version` is missing".into(),
            });
        }
    }
    serde_json::from_str(&text).map_err(json)
}

/// Serializes `value` as JSON that stays readable: containers nested up to two deep are
/// indented, deeper ones (pose rows, small config objects) go on one line.
pub(crate) fn to_json<T: Serialize>(value: &T) -> Result<String, serde_json::Error> {
    let mut out = Vec::new();
    let mut ser = serde_json::Serializer::with_formatter(&mut out, RowFormatter::default());
    value.serialize(&mut ser)?;
    out.push(b'\n');
    // serde_json only writes UTF-8.
    Ok(String::from_utf8(out).unwrap_or_default())
}

/// Writes `bytes` to `path` with [`crate::atomic::write_atomic`], so that a file that
/// exists is complete.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), DatasetError> {
    crate::atomic::write_atomic(path, bytes).map_err(|(p, e)| DatasetError::io(&p, e))
}

/// PNG bytes of an 8-bit RGB image (HWC).
pub(crate) fn encode_rgb(
    path: &Path,
    rgb: &[u8],
    width: usize,
    height: usize,
) -> Result<Vec<u8>, DatasetError> {
    let image = ImageBuffer::<Rgb<u8>, &[u8]>::from_raw(width as u32, height as u32, rgb)
        .ok_or_else(|| DatasetError::Invalid {
            path: path.to_path_buf(),
            reason: format!("colour buffer of {} bytes for {width}x{height}", rgb.len()),
        })?;
    encode(path, &image)
}

/// PNG bytes of depth in metres as 16-bit millimetres (rounded, clamped to 0..=65535;
/// non-finite values become 0, "nothing seen").
pub(crate) fn encode_depth(
    path: &Path,
    depth: &[f32],
    width: usize,
    height: usize,
) -> Result<Vec<u8>, DatasetError> {
    let mm: Vec<u16> = depth.iter().map(|&d| depth_to_mm(d)).collect();
    let image = ImageBuffer::<Luma<u16>, Vec<u16>>::from_raw(width as u32, height as u32, mm)
        .ok_or_else(|| DatasetError::Invalid {
            path: path.to_path_buf(),
            reason: format!(
                "depth buffer of {} values for {width}x{height}",
                depth.len()
            ),
        })?;
    encode(path, &image)
}

/// Depth in metres to stored millimetres.
pub fn depth_to_mm(d: f32) -> u16 {
    if d.is_finite() {
        (d * DEPTH_SCALE).round().clamp(0.0, u16::MAX as f32) as u16
    } else {
        0
    }
}

/// Stored millimetres to metres.
pub fn mm_to_depth(mm: u16) -> f32 {
    mm as f32 / DEPTH_SCALE
}

fn encode<P, C>(path: &Path, image: &ImageBuffer<P, C>) -> Result<Vec<u8>, DatasetError>
where
    P: image::PixelWithColorType,
    [P::Subpixel]: image::EncodableLayout,
    C: std::ops::Deref<Target = [P::Subpixel]>,
{
    let mut bytes = std::io::Cursor::new(Vec::new());
    image
        .write_to(&mut bytes, ImageFormat::Png)
        .map_err(|source| DatasetError::PngEncode {
            path: path.to_path_buf(),
            source,
        })?;
    Ok(bytes.into_inner())
}

fn decode(path: &Path) -> Result<DynamicImage, DatasetError> {
    let bytes = std::fs::read(path).map_err(|e| DatasetError::io(path, e))?;
    image::load_from_memory_with_format(&bytes, ImageFormat::Png).map_err(|source| {
        DatasetError::PngDecode {
            path: path.to_path_buf(),
            source,
        }
    })
}

fn format_error(path: &Path, image: &DynamicImage, expected: String) -> DatasetError {
    DatasetError::FrameFormat {
        path: path.to_path_buf(),
        expected,
        found: format!("{}x{} {:?}", image.width(), image.height(), image.color()),
    }
}

/// Reads an 8-bit RGB PNG of the given size.
pub(crate) fn decode_rgb(
    path: &Path,
    width: usize,
    height: usize,
) -> Result<Vec<u8>, DatasetError> {
    let image = decode(path)?;
    let fits = image.width() as usize == width && image.height() as usize == height;
    match image {
        DynamicImage::ImageRgb8(buffer) if fits => Ok(buffer.into_raw()),
        other => Err(format_error(
            path,
            &other,
            format!("{width}x{height} 8-bit RGB"),
        )),
    }
}

/// Reads a 16-bit grayscale millimetre PNG of the given size (millimetres, as stored).
pub(crate) fn decode_depth(
    path: &Path,
    width: usize,
    height: usize,
) -> Result<Vec<u16>, DatasetError> {
    let image = decode(path)?;
    let fits = image.width() as usize == width && image.height() as usize == height;
    match image {
        DynamicImage::ImageLuma16(buffer) if fits => Ok(buffer.into_raw()),
        other => Err(format_error(
            path,
            &other,
            format!("{width}x{height} 16-bit grayscale"),
        )),
    }
}

/// serde_json's pretty printer, except that containers deeper than [`Self::INDENTED`]
/// are written compactly (a pose row per line instead of a number per line).
#[derive(Default)]
struct RowFormatter {
    depth: usize,
    has_value: bool,
}

impl RowFormatter {
    const INDENTED: usize = 2;

    fn compact(&self) -> bool {
        self.depth > Self::INDENTED
    }

    fn newline<W: ?Sized + Write>(&self, w: &mut W) -> std::io::Result<()> {
        w.write_all(b"\n")?;
        for _ in 0..self.depth {
            w.write_all(b"  ")?;
        }
        Ok(())
    }

    fn open<W: ?Sized + Write>(&mut self, w: &mut W, bracket: &[u8]) -> std::io::Result<()> {
        self.depth += 1;
        self.has_value = false;
        w.write_all(bracket)
    }

    fn close<W: ?Sized + Write>(&mut self, w: &mut W, bracket: &[u8]) -> std::io::Result<()> {
        let compact = self.compact();
        self.depth -= 1;
        if self.has_value && !compact {
            self.newline(w)?;
        }
        w.write_all(bracket)
    }

    fn item<W: ?Sized + Write>(&mut self, w: &mut W, first: bool) -> std::io::Result<()> {
        if !first {
            w.write_all(b",")?;
        }
        if self.compact() {
            Ok(())
        } else {
            self.newline(w)
        }
    }
}

impl serde_json::ser::Formatter for RowFormatter {
    fn begin_array<W: ?Sized + Write>(&mut self, w: &mut W) -> std::io::Result<()> {
        self.open(w, b"[")
    }
    fn end_array<W: ?Sized + Write>(&mut self, w: &mut W) -> std::io::Result<()> {
        self.close(w, b"]")
    }
    fn begin_array_value<W: ?Sized + Write>(
        &mut self,
        w: &mut W,
        first: bool,
    ) -> std::io::Result<()> {
        self.item(w, first)
    }
    fn end_array_value<W: ?Sized + Write>(&mut self, _w: &mut W) -> std::io::Result<()> {
        self.has_value = true;
        Ok(())
    }
    fn begin_object<W: ?Sized + Write>(&mut self, w: &mut W) -> std::io::Result<()> {
        self.open(w, b"{")
    }
    fn end_object<W: ?Sized + Write>(&mut self, w: &mut W) -> std::io::Result<()> {
        self.close(w, b"}")
    }
    fn begin_object_key<W: ?Sized + Write>(
        &mut self,
        w: &mut W,
        first: bool,
    ) -> std::io::Result<()> {
        self.item(w, first)
    }
    fn begin_object_value<W: ?Sized + Write>(&mut self, w: &mut W) -> std::io::Result<()> {
        w.write_all(if self.compact() { b":" } else { b": " })
    }
    fn end_object_value<W: ?Sized + Write>(&mut self, _w: &mut W) -> std::io::Result<()> {
        self.has_value = true;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_layout_keeps_rows_on_one_line_and_parses_back() {
        #[derive(Serialize, Deserialize, PartialEq, Debug)]
        struct T {
            a: u32,
            rows: Vec<[f32; 2]>,
            empty: Vec<u8>,
        }
        let t = T {
            a: 1,
            rows: vec![[0.1, 2.0], [3.5, -1.0]],
            empty: vec![],
        };
        let text = to_json(&t).unwrap();
        assert_eq!(
            text,
            "{\n  \"a\": 1,\n  \"rows\": [\n    [0.1,2.0],\n    [3.5,-1.0]\n  ],\n  \"empty\": []\n}\n"
        );
        assert_eq!(serde_json::from_str::<T>(&text).unwrap(), t);
    }

    #[test]
    fn depth_millimetres_round_and_clamp() {
        assert_eq!(depth_to_mm(1.2344), 1234);
        assert_eq!(depth_to_mm(1.2346), 1235);
        assert_eq!(depth_to_mm(-0.5), 0);
        assert_eq!(depth_to_mm(100.0), 65535);
        assert_eq!(depth_to_mm(f32::NAN), 0);
    }
}
