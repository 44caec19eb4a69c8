//! Who may call: API keys from a file (`name:key` a line), sent as `Authorization: Bearer KEY`
//! over HTTP and as `authorization: Bearer KEY` metadata over gRPC, checked before a request
//! body is read. The file is read again on SIGHUP and when it changes; a reload that finds it
//! unreadable or empty keeps the keys in force (it never opens the server). Keys are compared
//! in constant time and never logged, counted or echoed; a key's name is what the logs and
//! metrics see.

use super::error::ApiError;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, RwLock};
use std::time::{Duration, SystemTime};
use subtle::ConstantTimeEq;

/// The access settings of a server.
#[derive(Debug, Clone)]
pub struct AuthConfig {
    /// The key file; `None`: every caller is admitted (as before keys existed).
    pub keys_file: Option<PathBuf>,
    /// How often the file is checked for a change (SIGHUP reloads at once).
    pub poll: Duration,
    /// `/metrics` needs a key too (default: open, for a scraper on a trusted network).
    pub metrics_need_key: bool,
    /// How long a key that asked counts as active and keeps its share of the pool.
    pub share_window: Duration,
}

impl Default for AuthConfig {
    fn default() -> Self {
        AuthConfig {
            keys_file: None,
            poll: Duration::from_secs(2),
            metrics_need_key: false,
            share_window: Duration::from_secs(5),
        }
    }
}

/// One caller's key.
struct Key {
    name: String,
    secret: Vec<u8>,
}

impl std::fmt::Debug for Key {
    /// The name only: a key is never printed.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Key({:?})", self.name)
    }
}

/// The keys in force and the file they come from.
pub struct Keys {
    path: PathBuf,
    current: RwLock<Arc<Vec<Key>>>,
    /// The file's modification time and length when last read.
    stamp: Mutex<Option<(SystemTime, u64)>>,
}

/// Parses a key file (`crate::api::key_file_entries`).
fn parse(text: &str) -> Result<Vec<Key>, String> {
    Ok(crate::api::key_file_entries(text)?
        .into_iter()
        .map(|(name, secret)| Key {
            name,
            secret: secret.into_bytes(),
        })
        .collect())
}

fn stamp(path: &Path) -> Option<(SystemTime, u64)> {
    let m = std::fs::metadata(path).ok()?;
    Some((m.modified().ok()?, m.len()))
}

fn read(path: &Path) -> Result<Vec<Key>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| e.to_string())?;
    parse(&text)
}

impl Keys {
    /// The keys of `path`; an unreadable, malformed or empty file is an error (the server
    /// does not start).
    pub fn load(path: &Path) -> anyhow::Result<Keys> {
        let before = stamp(path);
        let keys = read(path).map_err(|e| anyhow::anyhow!("--api-keys {}: {e}", path.display()))?;
        Ok(Keys {
            path: path.to_path_buf(),
            current: RwLock::new(Arc::new(keys)),
            stamp: Mutex::new(before),
        })
    }

    /// Reads the file again; on failure the keys in force stay, and the error says why.
    pub fn reload(&self) -> Result<usize, String> {
        let before = stamp(&self.path);
        *self.stamp.lock().unwrap() = before;
        let keys = read(&self.path)?;
        let n = keys.len();
        *self.current.write().unwrap() = Arc::new(keys);
        Ok(n)
    }

    /// Reloads when the file's modification time or length moved since the last read (a file
    /// gone missing counts once, not at every look).
    pub fn reload_if_changed(&self) -> Option<Result<usize, String>> {
        if stamp(&self.path) == *self.stamp.lock().unwrap() {
            return None;
        }
        Some(self.reload())
    }

    /// The name of the key in an `Authorization` value (`Bearer KEY`), or 401. Every key is
    /// compared, each in constant time, so the time taken says nothing of which came close.
    pub fn check(&self, authorization: Option<&[u8]>) -> Result<String, ApiError> {
        let Some(value) = authorization else {
            return Err(ApiError::Unauthenticated(
                "no API key (Authorization: Bearer KEY)".into(),
            ));
        };
        let token = value
            .strip_prefix(b"Bearer ")
            .or_else(|| value.strip_prefix(b"bearer "))
            .ok_or_else(|| {
                ApiError::Unauthenticated("the Authorization scheme is not Bearer".into())
            })?;
        let keys = self.current.read().unwrap().clone();
        let mut found: Option<&Key> = None;
        for k in keys.iter() {
            if bool::from(k.secret.as_slice().ct_eq(token)) {
                found = Some(k);
            }
        }
        found
            .map(|k| k.name.clone())
            .ok_or_else(|| ApiError::Unauthenticated("the API key is not valid".into()))
    }

    /// Re-reads the file on SIGHUP and when it changes, until the process ends.
    pub fn watch(self: &Arc<Self>, poll: Duration) {
        let keys = self.clone();
        tokio::spawn(async move {
            #[cfg(unix)]
            let mut hup =
                tokio::signal::unix::signal(tokio::signal::unix::SignalKind::hangup()).ok();
            let mut tick = tokio::time::interval(poll.max(Duration::from_millis(50)));
            loop {
                #[cfg(unix)]
                let hangup = async {
                    match hup.as_mut() {
                        Some(h) => h.recv().await,
                        None => std::future::pending().await,
                    }
                };
                #[cfg(not(unix))]
                let hangup = std::future::pending::<Option<()>>();
                let outcome = tokio::select! {
                    _ = hangup => Some(keys.reload()),
                    _ = tick.tick() => keys.reload_if_changed(),
                };
                match outcome {
                    Some(Ok(n)) => tracing::info!(keys = n, "API keys reloaded"),
                    Some(Err(e)) => {
                        tracing::warn!(error = %e, "API key file not reloaded; the keys in force stay")
                    }
                    None => {}
                }
            }
        });
    }
}

/// The keys of a server, if it has any: `check` admits everyone when it has none.
#[derive(Clone, Default)]
pub struct Access(pub Option<Arc<Keys>>);

impl Access {
    /// From the settings: loads and watches the key file, or says at start that there is none.
    pub fn start(cfg: &AuthConfig) -> anyhow::Result<Access> {
        let Some(path) = &cfg.keys_file else {
            tracing::warn!("no API keys configured (--api-keys): every caller is admitted");
            return Ok(Access(None));
        };
        let keys = Arc::new(Keys::load(path)?);
        tracing::info!(file = %path.display(), "API keys required");
        keys.watch(cfg.poll);
        Ok(Access(Some(keys)))
    }

    /// The caller's key name (`None` without keys), or 401.
    pub fn check(&self, authorization: Option<&[u8]>) -> Result<Option<String>, ApiError> {
        match &self.0 {
            None => Ok(None),
            Some(k) => k.check(authorization).map(Some),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_key_file_parses_and_bad_lines_are_named() {
        let k = parse("# fleet\nlabeller: s3cret\n\nalice:k2\n").unwrap();
        assert_eq!(k.len(), 2);
        assert_eq!(
            (k[0].name.as_str(), k[0].secret.as_slice()),
            ("labeller", &b"s3cret"[..])
        );
        assert_eq!(parse("a:1\nnokey\n").unwrap_err(), "line 2: not name:key");
        assert_eq!(parse("a:\n").unwrap_err(), "line 1: not name:key");
        assert!(parse("a:1\na:2\n").unwrap_err().contains("given twice"));
        assert_eq!(parse("# none\n").unwrap_err(), "no keys in it");
    }

    #[test]
    fn only_a_whole_key_passes_and_a_bad_reload_keeps_the_keys() {
        let dir = std::env::temp_dir().join(format!("ryolo-keys-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("keys");
        std::fs::write(&path, "alice:abcdef\nbob:123456\n").unwrap();
        let keys = Keys::load(&path).unwrap();
        assert_eq!(keys.check(Some(b"Bearer abcdef")).unwrap(), "alice");
        assert_eq!(keys.check(Some(b"Bearer 123456")).unwrap(), "bob");
        for bad in [
            &b"Bearer abcdeg"[..],
            b"Bearer abcde",
            b"Bearer ",
            b"Basic abcdef",
            b"abcdef",
        ] {
            assert!(
                matches!(keys.check(Some(bad)), Err(ApiError::Unauthenticated(_))),
                "{:?}",
                String::from_utf8_lossy(bad)
            );
        }
        assert!(keys.check(None).is_err());
        // Emptied: refused, the old keys stay.
        std::fs::write(&path, "").unwrap();
        assert_eq!(keys.reload().unwrap_err(), "no keys in it");
        assert_eq!(keys.check(Some(b"Bearer abcdef")).unwrap(), "alice");
        // Rotated: bob's key goes.
        std::fs::write(&path, "alice:abcdef\n").unwrap();
        assert_eq!(keys.reload().unwrap(), 1);
        assert!(keys.check(Some(b"Bearer 123456")).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
