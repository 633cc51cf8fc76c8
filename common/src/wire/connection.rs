//! Reading task frames off a byte stream (feature `tokio`).
//!
//! The socket owner for both daemons: it buffers bytes, asks
//! [`uav_to_edge::check`](crate::wire::uav_to_edge::check) whether a whole frame is
//! there, and hands out the frame's raw bytes, so a relay can forward them
//! without re-encoding and the edge can decode them. A length over the limit
//! is refused from the header alone, before its bytes are read or allocated.

use tokio::io::{AsyncRead, AsyncReadExt};

use crate::wire::uav_to_edge::{FrameError, Limits, check};

/// Why a connection stopped yielding frames.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error("{0}")]
    Frame(#[from] FrameError),
    #[error("peer closed the connection in the middle of a frame ({buffered} bytes buffered)")]
    TruncatedFrame { buffered: usize },
    #[error("read failed: {0}")]
    Io(#[from] std::io::Error),
}

/// A buffered reader of task frames.
#[derive(Debug)]
pub struct FrameReader<R> {
    inner: R,
    buf: Vec<u8>,
    limits: Limits,
}

impl<R: AsyncRead + Unpin> FrameReader<R> {
    pub fn new(inner: R, limits: Limits) -> Self {
        Self {
            inner,
            buf: Vec::with_capacity(64 * 1024),
            limits,
        }
    }

    /// The next whole frame, `Ok(None)` on a clean end of stream.
    pub async fn next_frame(&mut self) -> Result<Option<Vec<u8>>, ReadError> {
        loop {
            match check(&self.buf, &self.limits) {
                Ok(len) => {
                    let rest = self.buf.split_off(len);
                    return Ok(Some(std::mem::replace(&mut self.buf, rest)));
                }
                Err(FrameError::Incomplete { needed }) => {
                    // `needed` is bounded by the limits checked so far.
                    self.buf.reserve(needed.saturating_sub(self.buf.len()));
                }
                Err(e) => return Err(e.into()),
            }
            let start = self.buf.len();
            let want = self.buf.capacity().max(start + 4096);
            self.buf.resize(want, 0);
            let n = self.inner.read(&mut self.buf[start..]).await;
            let n = match n {
                Ok(n) => n,
                Err(e) => {
                    self.buf.truncate(start);
                    return Err(e.into());
                }
            };
            self.buf.truncate(start + n);
            if n == 0 {
                return if self.buf.is_empty() {
                    Ok(None)
                } else {
                    Err(ReadError::TruncatedFrame {
                        buffered: self.buf.len(),
                    })
                };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planning::level::CompressionLevel;
    use crate::wire::uav_to_edge::{Task, TaskHeader, encode};

    fn frame(id: u64, payload: usize) -> Vec<u8> {
        encode(&Task {
            header: TaskHeader {
                task_id: id,
                origin_uav: 1,
                target_id: 1,
                level: CompressionLevel::BEST,
                created_us: 0,
                scenario: "all".into(),
                ground_truth: None,
            },
            payload: vec![7; payload],
        })
    }

    #[tokio::test]
    async fn splits_a_stream_into_frames() {
        let mut bytes = frame(1, 10);
        bytes.extend(frame(2, 100_000));
        let mut r = FrameReader::new(bytes.as_slice(), Limits::default());
        assert_eq!(r.next_frame().await.unwrap(), Some(frame(1, 10)));
        assert_eq!(r.next_frame().await.unwrap(), Some(frame(2, 100_000)));
        assert!(r.next_frame().await.unwrap().is_none());
    }

    #[tokio::test]
    async fn eof_mid_frame_is_reported() {
        let bytes = frame(1, 50);
        let mut r = FrameReader::new(&bytes[..30], Limits::default());
        assert!(matches!(
            r.next_frame().await,
            Err(ReadError::TruncatedFrame { buffered: 30 })
        ));
    }

    #[tokio::test]
    async fn oversize_refused_from_header() {
        let bytes = frame(1, 5000);
        let limits = Limits {
            max_payload: 1000,
            ..Limits::default()
        };
        // Only the header has arrived; the limit is enforced anyway.
        let mut r = FrameReader::new(&bytes[..60], limits);
        assert!(matches!(
            r.next_frame().await,
            Err(ReadError::Frame(FrameError::PayloadTooLarge {
                len: 5000,
                max: 1000
            }))
        ));
    }
}
