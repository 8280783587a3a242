//! TensorBoard event files (`runs/<name>/tb/events.out.tfevents.*`): scalars,
//! histograms and text, which `tensorboard --logdir runs` and W&B read.
//!
//! Written by hand because no maintained crate writes them: the format is TFRecord
//! framing (length, masked CRC32C of the length, data, masked CRC32C of the data) around
//! `tensorflow.Event` protobufs. The few messages needed are declared here with `prost`'s
//! derive (no protoc), field numbers from tensorflow/core/util/event.proto and
//! framework/summary.proto. `tests/tensorboard.rs` reads the files back with the
//! `tensorboard` package's own reader.

use prost::Message;
use std::io::Write;
use std::path::{Path, PathBuf};

#[derive(Clone, PartialEq, Message)]
struct Event {
    #[prost(double, tag = "1")]
    wall_time: f64,
    #[prost(int64, tag = "2")]
    step: i64,
    /// `oneof what`: the first record names the format.
    #[prost(string, optional, tag = "3")]
    file_version: Option<String>,
    #[prost(message, optional, tag = "5")]
    summary: Option<Summary>,
}

#[derive(Clone, PartialEq, Message)]
struct Summary {
    #[prost(message, repeated, tag = "1")]
    value: Vec<Value>,
}

#[derive(Clone, PartialEq, Message)]
struct Value {
    #[prost(string, tag = "1")]
    tag: String,
    #[prost(float, optional, tag = "2")]
    simple_value: Option<f32>,
    #[prost(message, optional, tag = "5")]
    histo: Option<Histogram>,
    #[prost(message, optional, tag = "8")]
    tensor: Option<Tensor>,
    #[prost(message, optional, tag = "9")]
    metadata: Option<Metadata>,
}

#[derive(Clone, PartialEq, Message)]
struct Histogram {
    #[prost(double, tag = "1")]
    min: f64,
    #[prost(double, tag = "2")]
    max: f64,
    #[prost(double, tag = "3")]
    num: f64,
    #[prost(double, tag = "4")]
    sum: f64,
    #[prost(double, tag = "5")]
    sum_squares: f64,
    /// Right edges of the buckets.
    #[prost(double, repeated, tag = "6")]
    bucket_limit: Vec<f64>,
    #[prost(double, repeated, tag = "7")]
    bucket: Vec<f64>,
}

#[derive(Clone, PartialEq, Message)]
struct Tensor {
    /// DT_STRING = 7.
    #[prost(int32, tag = "1")]
    dtype: i32,
    #[prost(message, optional, tag = "2")]
    tensor_shape: Option<Shape>,
    #[prost(bytes = "vec", repeated, tag = "8")]
    string_val: Vec<Vec<u8>>,
}

#[derive(Clone, PartialEq, Message)]
struct Shape {}

#[derive(Clone, PartialEq, Message)]
struct Metadata {
    #[prost(message, optional, tag = "1")]
    plugin_data: Option<PluginData>,
}

#[derive(Clone, PartialEq, Message)]
struct PluginData {
    #[prost(string, tag = "1")]
    plugin_name: String,
}

fn masked_crc(b: &[u8]) -> u32 {
    let c = crc32c::crc32c(b);
    (c.rotate_right(15)).wrapping_add(0xa282_ead8)
}

/// One event file; every write is flushed, so a live `tensorboard` sees it.
pub struct EventWriter {
    path: PathBuf,
    file: std::io::BufWriter<std::fs::File>,
}

fn now() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64())
}

impl EventWriter {
    /// A new event file in `dir` (made if missing); a run resumed writes a second file,
    /// which TensorBoard reads as the same run.
    pub fn create(dir: &Path) -> std::io::Result<EventWriter> {
        std::fs::create_dir_all(dir)?;
        // A file name: only the host name's safe characters.
        let host: String = navrl_proto::Presence::of_process().host.chars().filter(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '.')).collect();
        let t = now();
        let path = dir.join(format!("events.out.tfevents.{}.{}.{}", t as u64, if host.is_empty() { "navrl" } else { &host }, std::process::id()));
        let file = std::io::BufWriter::new(std::fs::OpenOptions::new().create_new(true).write(true).open(&path)?);
        let mut w = EventWriter { path, file };
        w.event(Event { wall_time: t, step: 0, file_version: Some("brain.Event:2".into()), summary: None })?;
        Ok(w)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn event(&mut self, e: Event) -> std::io::Result<()> {
        let data = e.encode_to_vec();
        let len = (data.len() as u64).to_le_bytes();
        self.file.write_all(&len)?;
        self.file.write_all(&masked_crc(&len).to_le_bytes())?;
        self.file.write_all(&data)?;
        self.file.write_all(&masked_crc(&data).to_le_bytes())?;
        self.file.flush()
    }

    fn values(&mut self, step: u64, value: Vec<Value>) -> std::io::Result<()> {
        self.event(Event { wall_time: now(), step: step.min(i64::MAX as u64) as i64, file_version: None, summary: Some(Summary { value }) })
    }

    /// Scalars at one step; non-finite values are written as they are (TensorBoard
    /// shows them), so a diverging loss is visible.
    pub fn scalars(&mut self, step: u64, values: &[(&str, f64)]) -> std::io::Result<()> {
        self.values(step, values.iter().map(|(tag, v)| Value { tag: (*tag).into(), simple_value: Some(*v as f32), ..Default::default() }).collect())
    }

    /// A histogram of `xs` over `buckets` equal buckets between their min and max;
    /// non-finite values are left out.
    pub fn histogram(&mut self, step: u64, tag: &str, xs: &[f64], buckets: usize) -> std::io::Result<()> {
        let finite: Vec<f64> = xs.iter().copied().filter(|x| x.is_finite()).collect();
        if finite.is_empty() {
            return Ok(());
        }
        let (lo, hi) = finite.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), x| (l.min(*x), h.max(*x)));
        let n = buckets.max(1);
        let width = ((hi - lo) / n as f64).max(1e-12);
        let mut bucket = vec![0.0; n];
        for x in &finite {
            bucket[(((x - lo) / width) as usize).min(n - 1)] += 1.0;
        }
        let bucket_limit = (1..=n).map(|i| if i == n { hi } else { lo + width * i as f64 }).collect();
        let h = Histogram { min: lo, max: hi, num: finite.len() as f64, sum: finite.iter().sum(), sum_squares: finite.iter().map(|x| x * x).sum(), bucket_limit, bucket };
        self.values(step, vec![Value { tag: tag.into(), histo: Some(h), ..Default::default() }])
    }

    /// Text (markdown) for TensorBoard's text plugin.
    pub fn text(&mut self, step: u64, tag: &str, text: &str) -> std::io::Result<()> {
        let tensor = Tensor { dtype: 7, tensor_shape: Some(Shape {}), string_val: vec![text.as_bytes().to_vec()] };
        let metadata = Metadata { plugin_data: Some(PluginData { plugin_name: "text".into() }) };
        self.values(step, vec![Value { tag: tag.into(), tensor: Some(tensor), metadata: Some(metadata), ..Default::default() }])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_are_framed_with_masked_crc32c() {
        // CRC-32C's standard check value.
        assert_eq!(crc32c::crc32c(b"123456789"), 0xe306_9283, "CRC32C (Castagnoli), not CRC32");
        let dir = tempfile::tempdir().unwrap();
        let mut w = EventWriter::create(dir.path()).unwrap();
        w.scalars(5, &[("a", 1.5)]).unwrap();
        let b = std::fs::read(w.path()).unwrap();
        let mut at = 0;
        let mut events = vec![];
        while at < b.len() {
            let len = u64::from_le_bytes(b[at..at + 8].try_into().unwrap()) as usize;
            assert_eq!(u32::from_le_bytes(b[at + 8..at + 12].try_into().unwrap()), masked_crc(&b[at..at + 8]));
            let data = &b[at + 12..at + 12 + len];
            assert_eq!(u32::from_le_bytes(b[at + 12 + len..at + 16 + len].try_into().unwrap()), masked_crc(data));
            events.push(Event::decode(data).unwrap());
            at += 16 + len;
        }
        assert_eq!(events[0].file_version.as_deref(), Some("brain.Event:2"));
        let v = &events[1].summary.as_ref().unwrap().value[0];
        assert_eq!((events[1].step, v.tag.as_str(), v.simple_value), (5, "a", Some(1.5)));
    }
}
