//! Just enough HTTP/1.1 for the dashboard: reading one bounded request (head parsed by
//! `httparse`, body by `Content-Length`), and writing responses with `Connection: close`.
//! Every connection carries one request, so there is no keep-alive state to get wrong.

use std::io::{Read, Write};
use std::time::{Duration, Instant};

/// Largest request head accepted.
pub const MAX_HEAD: usize = 8 * 1024;
/// Largest request body accepted (forms with a token and nothing else).
pub const MAX_BODY: usize = 4 * 1024;

/// One parsed request.
#[derive(Debug)]
pub struct Request {
    pub method: String,
    /// The path without the query.
    pub path: String,
    pub headers: Vec<(String, String)>,
    pub body: Vec<u8>,
}

impl Request {
    /// The first header named `name` (case-insensitive).
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(n, _)| n.eq_ignore_ascii_case(name))
            .map(|(_, v)| v.as_str())
    }
}

/// Why a request could not be read; each maps to a status code (or to silently closing).
#[derive(Debug)]
pub enum ReadError {
    /// The client closed or timed out before sending a whole request.
    Gone,
    /// Malformed: 400.
    Bad(String),
    /// Too large: 431 (head) or 413 (body).
    TooLarge(u16),
}

/// Reads one request from `s` (whose read timeout bounds each read), giving up after
/// `deadline` in total so a client trickling bytes cannot hold a connection.
pub fn read_request<S: Read>(s: &mut S, deadline: Duration) -> Result<Request, ReadError> {
    let start = Instant::now();
    let mut buf = vec![0u8; MAX_HEAD];
    let mut n = 0;
    loop {
        if n == buf.len() {
            return Err(ReadError::TooLarge(431));
        }
        if start.elapsed() > deadline {
            return Err(ReadError::Gone);
        }
        let got = match s.read(&mut buf[n..]) {
            Ok(0) => return Err(ReadError::Gone),
            Ok(k) => k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(_) => return Err(ReadError::Gone),
        };
        n += got;
        let mut headers = [httparse::EMPTY_HEADER; 32];
        let mut req = httparse::Request::new(&mut headers);
        match req.parse(&buf[..n]) {
            Ok(httparse::Status::Partial) => continue,
            Err(e) => return Err(ReadError::Bad(format!("malformed request: {e}"))),
            Ok(httparse::Status::Complete(head_len)) => {
                let method = req.method.unwrap_or("").to_string();
                let target = req.path.unwrap_or("/");
                let path = target.split('?').next().unwrap_or("/").to_string();
                let headers: Vec<(String, String)> = req
                    .headers
                    .iter()
                    .map(|h| {
                        (
                            h.name.to_string(),
                            String::from_utf8_lossy(h.value).trim().to_string(),
                        )
                    })
                    .collect();
                let len = match headers
                    .iter()
                    .find(|(n, _)| n.eq_ignore_ascii_case("content-length"))
                {
                    None => 0,
                    Some((_, v)) => v
                        .parse::<usize>()
                        .map_err(|_| ReadError::Bad(format!("bad Content-Length {v:?}")))?,
                };
                if headers
                    .iter()
                    .any(|(n, _)| n.eq_ignore_ascii_case("transfer-encoding"))
                {
                    return Err(ReadError::Bad(
                        "chunked request bodies are not accepted".into(),
                    ));
                }
                if len > MAX_BODY {
                    return Err(ReadError::TooLarge(413));
                }
                let mut body = buf[head_len..n].to_vec();
                body.truncate(len);
                while body.len() < len {
                    if start.elapsed() > deadline {
                        return Err(ReadError::Gone);
                    }
                    let mut chunk = [0u8; 1024];
                    let want = (len - body.len()).min(chunk.len());
                    match s.read(&mut chunk[..want]) {
                        Ok(0) => return Err(ReadError::Gone),
                        Ok(k) => body.extend_from_slice(&chunk[..k]),
                        Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                        Err(_) => return Err(ReadError::Gone),
                    }
                }
                return Ok(Request {
                    method,
                    path,
                    headers,
                    body,
                });
            }
        }
    }
}

/// The reason phrase of the codes the dashboard uses.
pub fn reason(code: u16) -> &'static str {
    match code {
        200 => "OK",
        400 => "Bad Request",
        401 => "Unauthorized",
        403 => "Forbidden",
        404 => "Not Found",
        405 => "Method Not Allowed",
        409 => "Conflict",
        413 => "Payload Too Large",
        431 => "Request Header Fields Too Large",
        503 => "Service Unavailable",
        _ => "Error",
    }
}

/// Writes a whole response and flushes it.
pub fn respond<W: Write>(
    w: &mut W,
    code: u16,
    content_type: &str,
    body: &[u8],
) -> std::io::Result<()> {
    write!(
        w,
        "HTTP/1.1 {code} {}\r\nContent-Type: {content_type}\r\nContent-Length: {}\r\n\
         Cache-Control: no-store\r\nX-Content-Type-Options: nosniff\r\nConnection: close\r\n\r\n",
        reason(code),
        body.len()
    )?;
    w.write_all(body)?;
    w.flush()
}

/// A JSON response.
pub fn respond_json<W: Write>(w: &mut W, code: u16, v: &serde_json::Value) -> std::io::Result<()> {
    respond(w, code, "application/json", v.to_string().as_bytes())
}

/// A JSON error `{"error": message}`.
pub fn respond_error<W: Write>(w: &mut W, code: u16, message: &str) -> std::io::Result<()> {
    respond_json(w, code, &serde_json::json!({ "error": message }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_a_post_with_a_form_body_split_across_reads() {
        // A reader that hands out 7 bytes at a time, like a slow network.
        struct Trickle(Vec<u8>, usize);
        impl Read for Trickle {
            fn read(&mut self, b: &mut [u8]) -> std::io::Result<usize> {
                let k = (self.0.len() - self.1).min(7).min(b.len());
                b[..k].copy_from_slice(&self.0[self.1..self.1 + k]);
                self.1 += k;
                Ok(k)
            }
        }
        let raw = b"POST /stop?x=1 HTTP/1.1\r\nHost: a\r\nX-Navcam-Token: abc\r\n\
                    Content-Length: 9\r\n\r\ntoken=xyz"
            .to_vec();
        let r = read_request(&mut Trickle(raw, 0), Duration::from_secs(5)).unwrap();
        assert_eq!(r.method, "POST");
        assert_eq!(r.path, "/stop");
        assert_eq!(r.header("x-navcam-token"), Some("abc"));
        assert_eq!(r.body, b"token=xyz");
    }

    #[test]
    fn rejects_garbage_huge_heads_and_bodies() {
        let mut g: &[u8] = b"\x00\x01\x02 nonsense\r\n\r\n";
        assert!(matches!(
            read_request(&mut g, Duration::from_secs(1)),
            Err(ReadError::Bad(_))
        ));
        let big = format!("GET / HTTP/1.1\r\nX: {}\r\n\r\n", "a".repeat(MAX_HEAD));
        assert!(matches!(
            read_request(&mut big.as_bytes(), Duration::from_secs(1)),
            Err(ReadError::TooLarge(431))
        ));
        let body = b"POST /stop HTTP/1.1\r\nContent-Length: 999999\r\n\r\n";
        assert!(matches!(
            read_request(&mut &body[..], Duration::from_secs(1)),
            Err(ReadError::TooLarge(413))
        ));
        let cut = b"POST /stop HTTP/1.1\r\nContent-Length: 10\r\n\r\nabc";
        assert!(matches!(
            read_request(&mut &cut[..], Duration::from_secs(1)),
            Err(ReadError::Gone)
        ));
    }
}
