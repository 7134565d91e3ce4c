//! Who may use a server: the run's token, and the names and pages a request
//! may come by. The live page (`http`) and the Foxglove server (`foxglove`)
//! apply the same rules.

use axum::http::{HeaderMap, Uri, header};
use std::net::SocketAddr;

/// The token and the server's own names.
pub struct Gate {
    pub token: String,
    /// The names a request may give this server by (`Host`, and `Origin`
    /// after `http://`): its address, and the loopback names of its port;
    /// empty when it listens on every address (any name may reach it).
    pub hosts: Vec<String>,
}

impl Gate {
    pub fn new(token: String, addr: SocketAddr) -> Gate {
        let port = addr.port();
        let hosts = if addr.ip().is_unspecified() {
            Vec::new()
        } else {
            vec![addr.to_string(), format!("localhost:{port}"), format!("127.0.0.1:{port}"), format!("[::1]:{port}")]
        };
        Gate { token, hosts }
    }

    /// Whether the request carries the run's token (compared in constant
    /// time): `Authorization: Bearer TOKEN` or `?token=TOKEN`.
    pub fn authorised(&self, headers: &HeaderMap, uri: &Uri) -> bool {
        let bearer =
            headers.get(header::AUTHORIZATION).and_then(|v| v.to_str().ok()).and_then(|v| v.strip_prefix("Bearer "));
        let query = uri.query().into_iter().flat_map(|q| q.split('&')).find_map(|kv| kv.strip_prefix("token="));
        let same = |t: &str| {
            t.len() == self.token.len() && t.bytes().zip(self.token.bytes()).fold(0u8, |acc, (a, b)| acc | (a ^ b)) == 0
        };
        bearer.or(query).is_some_and(same)
    }

    /// Whether a browser sent this from another site's page, or by a name
    /// that is not this server's: its `Host` is not one of the server's own
    /// names (a page that rebinds its own name to 127.0.0.1 sends its own),
    /// or its `Origin` is neither this server as the request names it nor
    /// one of `origins` (whole, as `https://name`). A page elsewhere can make
    /// a browser send requests here; the token stops it, and this refuses it
    /// before the token is even looked at.
    pub fn cross_site(&self, headers: &HeaderMap, origins: &[&str]) -> bool {
        let host = headers.get(header::HOST).and_then(|h| h.to_str().ok());
        let ours = |h: &str| self.hosts.is_empty() || self.hosts.iter().any(|o| o.eq_ignore_ascii_case(h));
        let Some(host) = host.filter(|h| ours(h)) else { return true };
        let Some(origin) = headers.get(header::ORIGIN) else { return false };
        let Ok(origin) = origin.to_str() else { return true };
        let this = origin.strip_prefix("http://").is_some_and(|o| o.eq_ignore_ascii_case(host));
        !this && !origins.iter().any(|o| o.eq_ignore_ascii_case(origin))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn headers(pairs: &[(header::HeaderName, &str)]) -> HeaderMap {
        pairs.iter().map(|(k, v)| (k.clone(), v.parse().unwrap())).collect()
    }

    #[test]
    fn a_request_by_another_name_or_from_another_page_is_cross_site() {
        let gate = Gate::new("abc".into(), "127.0.0.1:8765".parse().unwrap());
        let app = ["https://app.foxglove.dev"];
        let host = (header::HOST, "127.0.0.1:8765");
        assert!(!gate.cross_site(&headers(std::slice::from_ref(&host)), &[]));
        assert!(!gate.cross_site(&headers(&[host.clone(), (header::ORIGIN, "http://127.0.0.1:8765")]), &[]));
        assert!(gate.cross_site(&headers(&[host.clone(), (header::ORIGIN, "https://app.foxglove.dev")]), &[]));
        assert!(!gate.cross_site(&headers(&[host.clone(), (header::ORIGIN, "https://app.foxglove.dev")]), &app));
        assert!(gate.cross_site(&headers(&[host.clone(), (header::ORIGIN, "https://evil.example")]), &app));
        assert!(gate.cross_site(&headers(&[(header::HOST, "evil.example:8765")]), &app));
        assert!(gate.cross_site(&headers(&[]), &app));
    }

    #[test]
    fn only_the_runs_token_is_authorised() {
        let gate = Gate::new("abc".into(), "127.0.0.1:8765".parse().unwrap());
        let none = HeaderMap::new();
        assert!(gate.authorised(&none, &"/?token=abc".parse().unwrap()));
        assert!(!gate.authorised(&none, &"/?token=abd".parse().unwrap()));
        assert!(!gate.authorised(&none, &"/?token=ab".parse().unwrap()));
        assert!(!gate.authorised(&none, &"/".parse().unwrap()));
        assert!(gate.authorised(&headers(&[(header::AUTHORIZATION, "Bearer abc")]), &"/".parse().unwrap()));
    }
}
