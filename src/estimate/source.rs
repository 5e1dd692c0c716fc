//! Frame sources: video files (FFmpeg through ffmpeg-next), image folders and cameras (feature `camera`).
//!
//! Every source streams: it fills one caller-owned [`Frame`] per call, so a long video is never held in memory and
//! the RGB buffer is reused from frame to frame. [`Prefetch`] moves any source onto its own thread so that decoding
//! overlaps with inference.

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::thread;

/// One decoded picture: tightly packed RGB24 rows (`width * 3` bytes each, no padding), top row first.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Frame {
    /// 0-based position in the source.
    pub index: u64,
    /// Presentation time in seconds from the start of the source.
    pub time_s: f64,
    /// Picture width, pixels.
    pub width: u32,
    /// Picture height, pixels.
    pub height: u32,
    /// `width * height * 3` bytes, R, G, B per pixel.
    pub rgb: Vec<u8>,
}

/// A source of frames could not be opened or read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SourceError {
    /// FFmpeg cannot open the file (missing, not a media file).
    #[error("{}: cannot open as a video: {message}", path.display())]
    OpenVideo {
        /// The video file.
        path: PathBuf,
        /// FFmpeg's message.
        message: String,
    },
    /// A media file without a video stream (audio only).
    #[error("{}: contains no video stream", path.display())]
    NoVideoStream {
        /// The media file.
        path: PathBuf,
    },
    /// A frame could not be decoded or converted to RGB24.
    #[error("{}: decoding failed at frame {index}: {message}", path.display())]
    Decode {
        /// The video file.
        path: PathBuf,
        /// The 0-based frame that failed.
        index: u64,
        /// FFmpeg's message.
        message: String,
    },
    /// The image folder cannot be listed.
    #[error("{}: cannot read the folder: {message}", path.display())]
    ReadFolder {
        /// The folder.
        path: PathBuf,
        /// What the operating system said.
        message: String,
    },
    /// The image folder holds no picture this source reads.
    #[error("{}: the folder holds no .png/.jpg/.jpeg images", path.display())]
    EmptyFolder {
        /// The folder.
        path: PathBuf,
    },
    /// One picture of an image folder cannot be decoded.
    #[error("{}: cannot decode the image: {message}", path.display())]
    Image {
        /// The picture.
        path: PathBuf,
        /// The decoder's message.
        message: String,
    },
    /// The camera cannot be opened or stopped delivering frames.
    #[error("camera {index} (/dev/video{index} on Linux): {message}")]
    Camera {
        /// The camera's index (`--camera N`).
        index: u32,
        /// The camera driver's message.
        message: String,
    },
    /// This build cannot do what was asked (a camera without the `camera` feature).
    #[error("{what}")]
    Unsupported {
        /// What is missing and how to get it.
        what: String,
    },
    /// The decoding thread of a [`Prefetch`] ended without an error of its own (it panicked).
    #[error("the frame-reading thread stopped unexpectedly")]
    ThreadLost,
}

/// Something that produces frames one by one.
pub trait FrameSource {
    /// Fills `frame` with the next picture and returns `true`, or returns `false` at the end of the source. The
    /// buffer in `frame.rgb` is reused (resized as needed).
    fn next_frame(&mut self, frame: &mut Frame) -> Result<bool, SourceError>;

    /// Total frame count when the container states it (for progress bars, and the truncation warning when fewer
    /// frames decode); for a Matroska/WebM file that ends before its declared end, the count its declared length
    /// implies. `None` for cameras and unknown lengths.
    fn frame_count_hint(&self) -> Option<u64> {
        None
    }

    /// Nominal frames per second, when known.
    fn fps_hint(&self) -> Option<f64> {
        None
    }
}

impl<S: FrameSource + ?Sized> FrameSource for Box<S> {
    fn next_frame(&mut self, frame: &mut Frame) -> Result<bool, SourceError> {
        (**self).next_frame(frame)
    }
    fn frame_count_hint(&self) -> Option<u64> {
        (**self).frame_count_hint()
    }
    fn fps_hint(&self) -> Option<f64> {
        (**self).fps_hint()
    }
}

// ---------------------------------------------------------------------------------------------------------------
// Video files

/// A video file decoded by FFmpeg and converted to RGB24 with swscale, one frame at a time.
pub struct VideoSource {
    path: PathBuf,
    input: ffmpeg_next::format::context::Input,
    decoder: ffmpeg_next::decoder::Video,
    scaler: Option<ScalerFor>,
    stream_index: usize,
    time_base_s: f64,
    fps: Option<f64>,
    frame_count: Option<u64>,
    decoded: ffmpeg_next::frame::Video,
    converted: ffmpeg_next::frame::Video,
    packet: ffmpeg_next::Packet,
    next_index: u64,
    first_timestamp: Option<i64>,
    input_exhausted: bool,
    decoder_drained: bool,
}

/// The swscale context and the source geometry it was made for; rebuilt if a stream changes size mid-way.
struct ScalerFor {
    context: ffmpeg_next::software::scaling::Context,
    format: ffmpeg_next::format::Pixel,
    width: u32,
    height: u32,
}

impl VideoSource {
    /// Opens `path` and its best video stream. `decoder_threads` = 0 lets FFmpeg choose.
    pub fn open(path: impl AsRef<Path>, decoder_threads: usize) -> Result<Self, SourceError> {
        let path = path.as_ref().to_path_buf();
        let open_error = |message: String| SourceError::OpenVideo {
            path: path.clone(),
            message,
        };
        ffmpeg_next::init().map_err(|e| open_error(e.to_string()))?;
        // FFmpeg's own log lines ("Packet corrupt", "partial file") would interleave with the progress bar; every
        // failure that matters reaches the user as an error or warning of ours instead.
        ffmpeg_next::util::log::set_level(ffmpeg_next::util::log::Level::Fatal);
        if !path.is_file() {
            return Err(open_error(
                if path.is_dir() {
                    "a folder, not a video (--images reads a folder of pictures)"
                } else if path.exists() {
                    "not a regular file"
                } else {
                    "no such file"
                }
                .into(),
            ));
        }
        let input = ffmpeg_next::format::input(&path).map_err(|e| open_error(e.to_string()))?;
        let stream = input
            .streams()
            .best(ffmpeg_next::media::Type::Video)
            .ok_or_else(|| SourceError::NoVideoStream { path: path.clone() })?;
        let stream_index = stream.index();
        let time_base = stream.time_base();
        let time_base_s = if time_base.denominator() != 0 {
            f64::from(time_base.numerator()) / f64::from(time_base.denominator())
        } else {
            0.0
        };
        let rate = stream.avg_frame_rate();
        let fps = (rate.denominator() != 0 && rate.numerator() > 0)
            .then(|| f64::from(rate.numerator()) / f64::from(rate.denominator()));
        let frame_count = u64::try_from(stream.frames())
            .ok()
            .filter(|&n| n > 0)
            .or_else(|| matroska_cut_short_count(&path, &input, &stream, fps));
        let mut context =
            ffmpeg_next::codec::context::Context::from_parameters(stream.parameters())
                .map_err(|e| open_error(e.to_string()))?;
        context.set_threading(ffmpeg_next::codec::threading::Config {
            kind: ffmpeg_next::codec::threading::Type::Frame,
            count: decoder_threads,
            ..Default::default()
        });
        let decoder = context
            .decoder()
            .video()
            .map_err(|e| open_error(format!("no decoder for the video stream: {e}")))?;
        if decoder.width() == 0 || decoder.height() == 0 {
            return Err(open_error("the video stream has no picture size".into()));
        }
        Ok(Self {
            path,
            input,
            decoder,
            scaler: None,
            stream_index,
            time_base_s,
            fps,
            frame_count,
            decoded: ffmpeg_next::frame::Video::empty(),
            converted: ffmpeg_next::frame::Video::empty(),
            packet: ffmpeg_next::Packet::empty(),
            next_index: 0,
            first_timestamp: None,
            input_exhausted: false,
            decoder_drained: false,
        })
    }

    fn decode_error(&self, message: impl ToString) -> SourceError {
        SourceError::Decode {
            path: self.path.clone(),
            index: self.next_index,
            message: message.to_string(),
        }
    }

    /// Feeds packets until the decoder yields a picture (true) or everything is drained (false).
    fn receive_picture(&mut self) -> Result<bool, SourceError> {
        loop {
            match self.decoder.receive_frame(&mut self.decoded) {
                Ok(()) => return Ok(true),
                Err(ffmpeg_next::Error::Eof) => {
                    self.decoder_drained = true;
                    return Ok(false);
                }
                Err(ffmpeg_next::Error::Other { errno }) if errno == ffmpeg_next::error::EAGAIN => {
                }
                Err(e) => return Err(self.decode_error(e)),
            }
            if self.input_exhausted {
                // Eof was sent; EAGAIN after that would be a decoder bug, treat it as the end.
                self.decoder_drained = true;
                return Ok(false);
            }
            match self.packet.read(&mut self.input) {
                Ok(()) => {
                    if self.packet.stream() == self.stream_index {
                        // A corrupt packet (truncated file) is skipped, as players do; the stream keeps going.
                        match self.decoder.send_packet(&self.packet) {
                            Ok(()) | Err(ffmpeg_next::Error::InvalidData) => {}
                            Err(e) => return Err(self.decode_error(e)),
                        }
                    }
                }
                Err(ffmpeg_next::Error::Eof) => {
                    self.input_exhausted = true;
                    self.decoder.send_eof().map_err(|e| self.decode_error(e))?;
                }
                // A truncated file ends in a short read: treat it as the end of the input.
                Err(_) => {
                    self.input_exhausted = true;
                    self.decoder.send_eof().map_err(|e| self.decode_error(e))?;
                }
            }
        }
    }

    fn convert_into(&mut self, frame: &mut Frame) -> Result<(), SourceError> {
        let (format, width, height) = (
            self.decoded.format(),
            self.decoded.width(),
            self.decoded.height(),
        );
        let stale = self
            .scaler
            .as_ref()
            .is_none_or(|s| s.format != format || s.width != width || s.height != height);
        if stale {
            let context = ffmpeg_next::software::scaling::Context::get(
                format,
                width,
                height,
                ffmpeg_next::format::Pixel::RGB24,
                width,
                height,
                ffmpeg_next::software::scaling::Flags::BILINEAR,
            )
            .map_err(|e| self.decode_error(format!("no RGB conversion: {e}")))?;
            let mut context = context;
            apply_colorspace(&mut context, &self.decoded);
            self.scaler = Some(ScalerFor {
                context,
                format,
                width,
                height,
            });
        }
        let Some(scaler) = self.scaler.as_mut() else {
            return Err(self.decode_error("no RGB conversion"));
        };
        scaler
            .context
            .run(&self.decoded, &mut self.converted)
            .map_err(|e| SourceError::Decode {
                path: self.path.clone(),
                index: self.next_index,
                message: e.to_string(),
            })?;
        let row_bytes = width as usize * 3;
        let stride = self.converted.stride(0);
        let data = self.converted.data(0);
        frame.width = width;
        frame.height = height;
        frame.rgb.resize(row_bytes * height as usize, 0);
        for (row, out) in frame.rgb.chunks_exact_mut(row_bytes).enumerate() {
            let start = row * stride;
            let Some(source_row) = data.get(start..start + row_bytes) else {
                return Err(self.decode_error("converted picture is shorter than its size"));
            };
            out.copy_from_slice(source_row);
        }
        Ok(())
    }
}

/// The frame count a Matroska/WebM file would have had, when it ends before the end its Segment declares (a cut or
/// unfinished download); `None` for a complete file or another container. Matroska states no frame count, and
/// matroskadec reports a cut file as a plain end of file, so without this a truncated MKV decodes its head silently.
/// A complete file gets no estimate: a length from duration × rate can exceed the true count (variable frame rate,
/// rounded durations) and would warn about a file that is whole.
fn matroska_cut_short_count(
    path: &Path,
    input: &ffmpeg_next::format::context::Input,
    stream: &ffmpeg_next::format::stream::Stream,
    fps: Option<f64>,
) -> Option<u64> {
    let format = input.format();
    if !format
        .name()
        .split(',')
        .any(|name| name == "matroska" || name == "webm")
    {
        return None;
    }
    if !matroska_ends_early(path) {
        return None;
    }
    let tags: Vec<(String, String)> = stream
        .metadata()
        .iter()
        .map(|(key, value)| (key.to_owned(), value.to_owned()))
        .collect();
    // mkvmerge's statistics tags state the count outright.
    if let Some(count) = tag(&tags, "NUMBER_OF_FRAMES")
        .and_then(|v| v.trim().parse::<u64>().ok())
        .filter(|&n| n > 0)
    {
        return Some(count);
    }
    let fps = fps.filter(|f| f.is_finite() && *f > 0.0)?;
    // The track's own length (FFmpeg's muxer writes it per track) before the Segment's, which also covers an audio
    // track that runs longer than the picture.
    let end_s = tag(&tags, "DURATION")
        .and_then(parse_tag_duration)
        .or_else(|| {
            let duration = input.duration();
            (duration > 0 && duration != ffmpeg_next::ffi::AV_NOPTS_VALUE)
                .then(|| duration as f64 / f64::from(ffmpeg_next::ffi::AV_TIME_BASE))
        })?;
    let time_base = stream.time_base();
    let start_s = if stream.start_time() != ffmpeg_next::ffi::AV_NOPTS_VALUE
        && time_base.denominator() != 0
    {
        stream.start_time() as f64 * f64::from(time_base.numerator())
            / f64::from(time_base.denominator())
    } else {
        0.0
    };
    // Rounded down: a millisecond-rounded length may not overstate the count and name frames that never existed.
    let count = ((end_s - start_s) * fps + 1e-6).floor();
    (count.is_finite() && count >= 1.0).then_some(count as u64)
}

/// A Matroska tag's value; FFmpeg appends `-<language>` to the name of a tag that has one.
fn tag<'a>(tags: &'a [(String, String)], name: &str) -> Option<&'a str> {
    tags.iter()
        .find(|(key, _)| {
            key.strip_prefix(name)
                .is_some_and(|rest| rest.is_empty() || rest.starts_with('-'))
        })
        .map(|(_, value)| value.as_str())
}

/// A Matroska `DURATION` tag (`HH:MM:SS.fraction`) in seconds.
fn parse_tag_duration(text: &str) -> Option<f64> {
    let mut parts = text.trim().split(':');
    let (hours, minutes, seconds) = (parts.next()?, parts.next()?, parts.next()?);
    if parts.next().is_some() {
        return None;
    }
    let seconds = hours.parse::<u32>().ok()? as f64 * 3600.0
        + minutes.parse::<u32>().ok()? as f64 * 60.0
        + seconds.parse::<f64>().ok()?;
    (seconds.is_finite() && seconds > 0.0).then_some(seconds)
}

/// Whether the file is shorter than its Matroska Segment declares. A muxer that could seek back (FFmpeg, mkvmerge
/// writing a file) fills in the Segment's size when it finishes, so a complete file is never shorter; a live stream
/// leaves the size unknown, and then nothing can be told.
fn matroska_ends_early(path: &Path) -> bool {
    use std::io::Read;
    let Ok(file) = std::fs::File::open(path) else {
        return false;
    };
    let Ok(length) = file.metadata().map(|m| m.len()) else {
        return false;
    };
    // The EBML header is a few dozen bytes; the Segment's size follows it.
    let mut head = Vec::with_capacity(4096);
    if file.take(4096).read_to_end(&mut head).is_err() {
        return false;
    }
    matroska_segment_end(&head).is_some_and(|end| length < end)
}

/// The byte offset where the Segment of a Matroska file ends, from the file's first bytes; `None` when its size is
/// unknown or the bytes are not Matroska.
fn matroska_segment_end(head: &[u8]) -> Option<u64> {
    const EBML: u32 = 0x1A45_DFA3;
    const SEGMENT: u32 = 0x1853_8067;
    const VOID: u32 = 0xEC;
    let mut at = 0usize;
    loop {
        let (id, id_len) = ebml_id(head.get(at..)?)?;
        let (size, size_len) = ebml_size(head.get(at + id_len..)?)?;
        let data = at + id_len + size_len;
        match id {
            SEGMENT if at > 0 => return (data as u64).checked_add(size?),
            EBML if at == 0 => {}
            VOID if at > 0 => {}
            _ => return None,
        }
        at = data.checked_add(usize::try_from(size?).ok()?)?;
    }
}

/// An EBML element ID (its length marker kept, as the specification writes IDs) and its length in bytes.
fn ebml_id(bytes: &[u8]) -> Option<(u32, usize)> {
    let first = *bytes.first()?;
    let len = first.leading_zeros() as usize + 1;
    if len > 4 {
        return None;
    }
    let id = bytes
        .get(..len)?
        .iter()
        .fold(0u32, |id, &b| (id << 8) | u32::from(b));
    Some((id, len))
}

/// An EBML element's data size (`None` inside when it is "unknown", all value bits set) and its length in bytes.
fn ebml_size(bytes: &[u8]) -> Option<(Option<u64>, usize)> {
    let first = *bytes.first()?;
    let len = first.leading_zeros() as usize + 1;
    if len > 8 {
        return None;
    }
    let value_bits = 7 * len;
    let marker_free = u64::from(first) & (0xFF >> len);
    let value = bytes
        .get(1..len)?
        .iter()
        .fold(marker_free, |v, &b| (v << 8) | u64::from(b));
    let unknown = value == (1u64 << value_bits) - 1;
    Some(((!unknown).then_some(value), len))
}

/// Tells swscale the stream's YUV matrix and range. Without this it assumes BT.601 limited range, which shifts HD
/// (BT.709) colours by a few grey levels; the ffmpeg command line does set them, and the reference fixture is
/// decoded by it.
fn apply_colorspace(
    context: &mut ffmpeg_next::software::scaling::Context,
    picture: &ffmpeg_next::frame::Video,
) {
    use ffmpeg_next::ffi;
    use ffmpeg_next::util::color::{Range, Space};
    let matrix = match picture.color_space() {
        Space::BT709 => ffi::SWS_CS_ITU709,
        Space::FCC => ffi::SWS_CS_FCC,
        Space::SMPTE240M => ffi::SWS_CS_SMPTE240M,
        Space::BT2020NCL | Space::BT2020CL => ffi::SWS_CS_BT2020,
        _ => ffi::SWS_CS_DEFAULT,
    };
    let source_full_range = i32::from(picture.color_range() == Range::JPEG);
    // SAFETY: the context pointer is valid for the lifetime of `context`; sws_getCoefficients returns pointers to
    // static tables; brightness/contrast/saturation are swscale's neutral 16.16 fixed-point values.
    unsafe {
        let table = ffi::sws_getCoefficients(matrix);
        let rgb_table = ffi::sws_getCoefficients(ffi::SWS_CS_DEFAULT);
        ffi::sws_setColorspaceDetails(
            context.as_mut_ptr(),
            table,
            source_full_range,
            rgb_table,
            1,
            0,
            1 << 16,
            1 << 16,
        );
    }
}

impl FrameSource for VideoSource {
    fn next_frame(&mut self, frame: &mut Frame) -> Result<bool, SourceError> {
        if self.decoder_drained {
            return Ok(false);
        }
        if !self.receive_picture()? {
            // `esfp estimate` compares its own count with the hint; `esfp run` and other library users only learn
            // of a cut-short file here. Printed only where a tracing subscriber is installed (not by `estimate`).
            if let Some(announced) = self.frame_count
                && self.next_index < announced
            {
                tracing::warn!(
                    "{}: announces {announced} frames but only {} could be decoded (truncated or damaged file?)",
                    self.path.display(),
                    self.next_index
                );
            }
            return Ok(false);
        }
        self.convert_into(frame)?;
        let index = self.next_index;
        let timestamp = self.decoded.timestamp();
        frame.index = index;
        frame.time_s = match (timestamp, self.time_base_s > 0.0) {
            (Some(t), true) => {
                let first = *self.first_timestamp.get_or_insert(t);
                (t - first) as f64 * self.time_base_s
            }
            _ => index as f64 / self.fps.unwrap_or(30.0),
        };
        self.next_index += 1;
        Ok(true)
    }

    fn frame_count_hint(&self) -> Option<u64> {
        self.frame_count
    }

    fn fps_hint(&self) -> Option<f64> {
        self.fps
    }
}

// ---------------------------------------------------------------------------------------------------------------
// Image folders

/// The .png/.jpg/.jpeg files of a folder in sorted file-name order, one frame each, timed at `fps`.
pub struct ImageFolderSource {
    files: Vec<PathBuf>,
    next: usize,
    fps: f64,
}

impl ImageFolderSource {
    /// Lists the images of `folder`; an empty folder is an error (a typo in the path should not look like "no
    /// person"). Frames are `1/fps` seconds apart.
    pub fn open(folder: impl AsRef<Path>, fps: f64) -> Result<Self, SourceError> {
        let folder = folder.as_ref();
        let entries = std::fs::read_dir(folder).map_err(|e| SourceError::ReadFolder {
            path: folder.to_path_buf(),
            message: e.to_string(),
        })?;
        let mut files = Vec::new();
        for entry in entries {
            let entry = entry.map_err(|e| SourceError::ReadFolder {
                path: folder.to_path_buf(),
                message: e.to_string(),
            })?;
            let path = entry.path();
            let is_image = path
                .extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg"));
            if is_image && path.is_file() {
                files.push(path);
            }
        }
        if files.is_empty() {
            return Err(SourceError::EmptyFolder {
                path: folder.to_path_buf(),
            });
        }
        files.sort();
        Ok(Self {
            files,
            next: 0,
            fps: if fps > 0.0 { fps } else { 30.0 },
        })
    }

    /// The files in the order they are served.
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }
}

/// Decodes one image file into `frame` (RGB24), keeping `frame.index` and `frame.time_s` as they are.
pub fn load_image_into(path: &Path, frame: &mut Frame) -> Result<(), SourceError> {
    let image = image::open(path).map_err(|e| SourceError::Image {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let rgb = image.into_rgb8();
    frame.width = rgb.width();
    frame.height = rgb.height();
    frame.rgb = rgb.into_raw();
    Ok(())
}

impl FrameSource for ImageFolderSource {
    fn next_frame(&mut self, frame: &mut Frame) -> Result<bool, SourceError> {
        let Some(path) = self.files.get(self.next) else {
            return Ok(false);
        };
        load_image_into(path, frame)?;
        frame.index = self.next as u64;
        frame.time_s = self.next as f64 / self.fps;
        self.next += 1;
        Ok(true)
    }

    fn frame_count_hint(&self) -> Option<u64> {
        Some(self.files.len() as u64)
    }

    fn fps_hint(&self) -> Option<f64> {
        Some(self.fps)
    }
}

// ---------------------------------------------------------------------------------------------------------------
// Cameras

/// A live camera through nokhwa (V4L2 on Linux). Built only with the `camera` feature.
#[cfg(feature = "camera")]
pub struct CameraSource {
    index: u32,
    camera: nokhwa::Camera,
    start: std::time::Instant,
    next_index: u64,
}

#[cfg(feature = "camera")]
impl CameraSource {
    /// Opens camera `index` at its highest frame rate, decoding to RGB.
    pub fn open(index: u32) -> Result<Self, SourceError> {
        use nokhwa::pixel_format::RgbFormat;
        use nokhwa::utils::{CameraIndex, RequestedFormat, RequestedFormatType};
        let camera_error = |e: nokhwa::NokhwaError| SourceError::Camera {
            index,
            message: e.to_string(),
        };
        let requested =
            RequestedFormat::new::<RgbFormat>(RequestedFormatType::AbsoluteHighestFrameRate);
        let mut camera =
            nokhwa::Camera::new(CameraIndex::Index(index), requested).map_err(camera_error)?;
        camera.open_stream().map_err(camera_error)?;
        Ok(Self {
            index,
            camera,
            start: std::time::Instant::now(),
            next_index: 0,
        })
    }
}

#[cfg(feature = "camera")]
impl FrameSource for CameraSource {
    fn next_frame(&mut self, frame: &mut Frame) -> Result<bool, SourceError> {
        use nokhwa::pixel_format::RgbFormat;
        let camera_error = |e: nokhwa::NokhwaError| SourceError::Camera {
            index: self.index,
            message: e.to_string(),
        };
        let buffer = self.camera.frame().map_err(camera_error)?;
        let time_s = self.start.elapsed().as_secs_f64();
        let resolution = buffer.resolution();
        frame.width = resolution.width();
        frame.height = resolution.height();
        frame
            .rgb
            .resize(frame.width as usize * frame.height as usize * 3, 0);
        buffer
            .decode_image_to_buffer::<RgbFormat>(&mut frame.rgb)
            .map_err(camera_error)?;
        frame.index = self.next_index;
        frame.time_s = time_s;
        self.next_index += 1;
        Ok(true)
    }
}

/// Opens camera `index` (needs the `camera` feature).
pub fn open_camera(index: u32) -> Result<Box<dyn FrameSource>, SourceError> {
    #[cfg(feature = "camera")]
    {
        CameraSource::open(index).map(|c| Box::new(c) as Box<dyn FrameSource>)
    }
    #[cfg(not(feature = "camera"))]
    {
        let _ = index;
        Err(SourceError::Unsupported {
            what: "this esfp was built without camera support; rebuild with the `camera` feature (on by default)"
                .into(),
        })
    }
}

// ---------------------------------------------------------------------------------------------------------------
// Decoding on another thread

/// Runs a source on its own thread, a few frames ahead of the consumer, so that decoding overlaps with inference.
/// Buffers travel back and forth, so no frame is allocated after the first few.
pub struct Prefetch {
    full: mpsc::Receiver<Result<Option<Frame>, SourceError>>,
    empty: mpsc::SyncSender<Frame>,
    frame_count: Option<u64>,
    fps: Option<f64>,
    finished: bool,
    worker: Option<thread::JoinHandle<()>>,
}

impl Prefetch {
    /// Opens the source with `open` on a new thread (some sources, FFmpeg's scaler among them, must live on the
    /// thread that uses them) and keeps up to `depth` decoded frames ready.
    pub fn spawn<S, F>(open: F, depth: usize) -> Result<Self, SourceError>
    where
        S: FrameSource,
        F: FnOnce() -> Result<S, SourceError> + Send + 'static,
    {
        let depth = depth.max(1);
        let (full_tx, full) = mpsc::sync_channel::<Result<Option<Frame>, SourceError>>(depth);
        let (empty, empty_rx) = mpsc::sync_channel::<Frame>(depth + 2);
        let (hint_tx, hint_rx) = mpsc::channel::<Result<(Option<u64>, Option<f64>), SourceError>>();
        for _ in 0..depth + 1 {
            let _ = empty.try_send(Frame::default());
        }
        let worker = thread::Builder::new()
            .name("esfp-frames".into())
            .spawn(move || {
                let mut source = match open() {
                    Ok(source) => {
                        let _ = hint_tx.send(Ok((source.frame_count_hint(), source.fps_hint())));
                        source
                    }
                    Err(e) => {
                        let _ = hint_tx.send(Err(e));
                        return;
                    }
                };
                while let Ok(mut frame) = empty_rx.recv() {
                    let outcome = match source.next_frame(&mut frame) {
                        Ok(true) => Ok(Some(frame)),
                        Ok(false) => Ok(None),
                        Err(e) => Err(e),
                    };
                    let last = !matches!(outcome, Ok(Some(_)));
                    if full_tx.send(outcome).is_err() || last {
                        return;
                    }
                }
            })
            .map_err(|e| SourceError::Unsupported {
                what: format!("cannot start the frame-reading thread: {e}"),
            })?;
        let (frame_count, fps) = hint_rx.recv().map_err(|_| SourceError::ThreadLost)??;
        Ok(Self {
            full,
            empty,
            frame_count,
            fps,
            finished: false,
            worker: Some(worker),
        })
    }
}

impl FrameSource for Prefetch {
    fn next_frame(&mut self, frame: &mut Frame) -> Result<bool, SourceError> {
        if self.finished {
            return Ok(false);
        }
        match self.full.recv() {
            Ok(Ok(Some(mut ready))) => {
                std::mem::swap(frame, &mut ready);
                // The consumer's old buffer goes back to be filled again.
                let _ = self.empty.try_send(ready);
                Ok(true)
            }
            Ok(Ok(None)) => {
                self.finished = true;
                Ok(false)
            }
            Ok(Err(e)) => {
                self.finished = true;
                Err(e)
            }
            Err(_) => {
                self.finished = true;
                Err(SourceError::ThreadLost)
            }
        }
    }

    fn frame_count_hint(&self) -> Option<u64> {
        self.frame_count
    }

    fn fps_hint(&self) -> Option<f64> {
        self.fps
    }
}

impl Drop for Prefetch {
    fn drop(&mut self) {
        // Closing our ends lets the worker's blocking send/recv fail, so it exits before we join it.
        let (_, dead_rx) = mpsc::sync_channel(0);
        drop(std::mem::replace(&mut self.full, dead_rx));
        let (dead_tx, _) = mpsc::sync_channel(0);
        drop(std::mem::replace(&mut self.empty, dead_tx));
        if let Some(worker) = self.worker.take() {
            let _ = worker.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn image_folders_stream_in_file_name_order_through_the_prefetch_thread() {
        let dir = tempfile::tempdir().unwrap();
        for (name, grey) in [("b.png", 20u8), ("a.png", 10), ("c.jpg", 30)] {
            let picture = image::RgbImage::from_pixel(4, 3, image::Rgb([grey, grey, grey]));
            picture.save(dir.path().join(name)).unwrap();
        }
        std::fs::write(dir.path().join("notes.txt"), "ignored").unwrap();
        let folder = dir.path().to_path_buf();
        let mut source = Prefetch::spawn(move || ImageFolderSource::open(folder, 10.0), 2).unwrap();
        assert_eq!(source.frame_count_hint(), Some(3));
        let mut frame = Frame::default();
        let mut seen = Vec::new();
        while source.next_frame(&mut frame).unwrap() {
            assert_eq!((frame.width, frame.height, frame.rgb.len()), (4, 3, 36));
            seen.push((frame.index, frame.time_s, frame.rgb[0]));
        }
        assert_eq!(seen.len(), 3);
        assert_eq!((seen[0].0, seen[0].2), (0, 10));
        assert_eq!((seen[1].0, seen[1].2), (1, 20));
        assert!((seen[2].1 - 0.2).abs() < 1e-12);
        // JPEG is lossy: near, not equal.
        assert!(seen[2].2.abs_diff(30) <= 2);
        assert!(!source.next_frame(&mut frame).unwrap(), "stays finished");
    }

    /// The first bytes FFmpeg writes for a WebM file: the EBML header (DocType "webm"), then the Segment's ID and
    /// its 8-byte size.
    fn webm_head(segment_size: [u8; 8]) -> Vec<u8> {
        let mut head = vec![
            0x1A, 0x45, 0xDF, 0xA3, 0x9F, 0x42, 0x86, 0x81, 0x01, 0x42, 0xF7, 0x81, 0x01, 0x42,
            0xF2, 0x81, 0x04, 0x42, 0xF3, 0x81, 0x08, 0x42, 0x82, 0x84, b'w', b'e', b'b', b'm',
            0x42, 0x87, 0x81, 0x02, 0x42, 0x85, 0x81, 0x02, 0x18, 0x53, 0x80, 0x67,
        ];
        head.extend(segment_size);
        head.extend([0x11, 0x4D, 0x9B, 0x74]);
        head
    }

    #[test]
    fn the_matroska_segment_end_comes_from_the_head_of_the_file() {
        // 0x769E bytes of Segment after the 48 bytes of header: a complete file is 30,414 bytes long.
        let sized = webm_head([0x01, 0, 0, 0, 0, 0, 0x76, 0x9E]);
        assert_eq!(matroska_segment_end(&sized), Some(48 + 0x769E));
        // A live stream's Segment has the reserved "unknown" size: nothing to compare with.
        let live = webm_head([0x01, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF]);
        assert_eq!(matroska_segment_end(&live), None);
        // A Void element between the header and the Segment is skipped.
        let mut padded = sized[..36].to_vec();
        padded.extend([0xEC, 0x82, 0, 0]);
        padded.extend(&sized[36..]);
        assert_eq!(matroska_segment_end(&padded), Some(52 + 0x769E));
        // Not Matroska, or cut inside the header.
        assert_eq!(matroska_segment_end(b"\0\0\0\x20ftypisom"), None);
        assert_eq!(matroska_segment_end(&sized[..30]), None);
        assert_eq!(matroska_segment_end(&[]), None);
    }

    #[test]
    fn matroska_duration_tags_read_as_seconds() {
        assert_eq!(parse_tag_duration("00:00:17.184000000"), Some(17.184));
        assert_eq!(parse_tag_duration("01:02:03.5"), Some(3723.5));
        assert_eq!(parse_tag_duration("17.184"), None);
        assert_eq!(parse_tag_duration("00:00:00.000000000"), None);
        let tags = vec![
            ("DURATION-eng".to_owned(), "00:00:01.000000000".to_owned()),
            ("NUMBER_OF_FRAMES_X".to_owned(), "9".to_owned()),
        ];
        assert_eq!(tag(&tags, "DURATION"), Some("00:00:01.000000000"));
        assert_eq!(tag(&tags, "NUMBER_OF_FRAMES"), None);
    }

    #[test]
    fn a_broken_image_names_its_file() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("x.png"), b"not a png").unwrap();
        let mut source = ImageFolderSource::open(dir.path(), 30.0).unwrap();
        let error = source.next_frame(&mut Frame::default()).unwrap_err();
        assert!(error.to_string().contains("x.png"), "{error}");
        let missing = ImageFolderSource::open(dir.path().join("nope"), 30.0)
            .err()
            .unwrap();
        assert!(missing.to_string().contains("nope"), "{missing}");
    }
}
