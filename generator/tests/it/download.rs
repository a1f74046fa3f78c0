//! Verified, resumable downloads against an HTTP server on 127.0.0.1 that the test starts (these
//! machines cannot reach the real ones): a plain download, a second run that downloads nothing,
//! a connection dropped half way that resumes with a range request, transient 503s retried, a
//! corrupt file that never lands under its final name; `synthgen model fetch-weights` /
//! `train --pretrained imagenet` and `synthgen hdri fetch` (against a fake Poly Haven API)
//! through the command line.

use std::io::Cursor;
use std::path::Path;
use std::process::Command;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use indicatif::ProgressBar;
use sha2::{Digest, Sha256};
use synthgen::download::{partial_path, Checksum, Download, DownloadError, Downloader, Fetched};

/// What the server does with the next requests, and what it saw.
#[derive(Default)]
struct Behaviour {
    /// Answer this many requests with 503 first.
    unavailable: usize,
    /// Cut this many responses off half way (the connection drops).
    truncated: usize,
    /// `(path, Range header)` of every request.
    requests: Vec<(String, Option<String>)>,
    user_agents: Vec<String>,
}

struct Server {
    base: String,
    behaviour: Arc<Mutex<Behaviour>>,
}

/// Serves the files `files` makes from the server's address (`path with query → bytes`),
/// honouring `Range: bytes=N-`.
fn serve(files: impl FnOnce(&str) -> Vec<(String, Vec<u8>)>) -> Server {
    let server = tiny_http::Server::http("127.0.0.1:0").unwrap();
    let base = format!("http://{}", server.server_addr().to_ip().unwrap());
    let files = files(&base);
    let behaviour = Arc::new(Mutex::new(Behaviour::default()));
    let state = behaviour.clone();
    std::thread::spawn(move || {
        for request in server.incoming_requests() {
            let header = |name: &'static str| request.headers().iter().find(|h| h.field.equiv(name)).map(|h| h.value.to_string());
            let range = header("Range");
            let mut b = state.lock().unwrap();
            b.requests.push((request.url().to_owned(), range.clone()));
            b.user_agents.extend(header("User-Agent"));
            if b.unavailable > 0 {
                b.unavailable -= 1;
                drop(b);
                let _ = request.respond(tiny_http::Response::empty(503));
                continue;
            }
            let Some((_, bytes)) = files.iter().find(|(p, _)| *p == request.url()) else {
                drop(b);
                let _ = request.respond(tiny_http::Response::empty(404));
                continue;
            };
            let start: usize = range.as_deref().and_then(|r| r.strip_prefix("bytes=")?.strip_suffix('-')?.parse().ok()).unwrap_or(0);
            let body = bytes[start.min(bytes.len())..].to_vec();
            let status = if start > 0 { 206 } else { 200 };
            let length = body.len();
            // A dropped connection: the stated length, half the bytes, then the socket closes.
            let (sent, headers) = if b.truncated > 0 {
                b.truncated -= 1;
                (body[..length / 2].to_vec(), vec![tiny_http::Header::from_bytes("Connection", "close").unwrap()])
            } else {
                (body, vec![])
            };
            drop(b);
            let response = tiny_http::Response::new(status.into(), headers, Cursor::new(sent), Some(length), None);
            let _ = request.respond(response.with_chunked_threshold(usize::MAX));
        }
    });
    Server { base, behaviour }
}

fn file_bytes() -> Vec<u8> {
    (0..300_000u32).flat_map(|i| (i.wrapping_mul(2_654_435_761) >> 7).to_le_bytes()).collect()
}

fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

fn quick() -> Downloader {
    Downloader::new(Duration::from_secs(5), Duration::from_secs(2)).with_backoff(Duration::from_millis(10))
}

#[test]
fn a_download_is_verified_resumed_retried_and_never_lands_corrupt() {
    let bytes = file_bytes();
    let prefix = sha256_hex(&bytes)[..8].to_owned();
    let server = serve(|_| vec![("/w.pth".into(), bytes.clone())]);
    let dir = tempfile::tempdir().unwrap();
    let dest = dir.path().join("weights").join("w.pth");
    let download = Download {
        url: format!("{}/w.pth", server.base),
        dest: dest.clone(),
        checksum: Checksum::Sha256Prefix(prefix.clone()),
        size: Some(bytes.len() as u64),
    };
    let bar = ProgressBar::hidden();

    // Two 503s, then a connection dropped half way: retried, and resumed from the half.
    {
        let mut b = server.behaviour.lock().unwrap();
        b.unavailable = 2;
        b.truncated = 1;
    }
    let fetched = quick().fetch(&download, &bar).unwrap();
    assert_eq!(fetched, Fetched::Downloaded { bytes: bytes.len() as u64, resumed: false });
    assert_eq!(std::fs::read(&dest).unwrap(), bytes);
    assert!(!partial_path(&dest).exists());
    {
        let b = server.behaviour.lock().unwrap();
        let ranges: Vec<Option<String>> = b.requests.iter().map(|(_, r)| r.clone()).collect();
        let half = bytes.len() / 2;
        assert_eq!(ranges, [None, None, None, Some(format!("bytes={half}-"))], "{:?}", b.requests);
        assert!(b.user_agents.iter().all(|ua| ua.starts_with("synthgen/")), "{:?}", b.user_agents);
    }

    // A second run finds the verified file and asks the server for nothing.
    assert_eq!(quick().fetch(&download, &bar).unwrap(), Fetched::Present);
    assert_eq!(server.behaviour.lock().unwrap().requests.len(), 4);

    // A partial file left by an earlier, killed run is resumed.
    std::fs::remove_file(&dest).unwrap();
    std::fs::write(partial_path(&dest), &bytes[..1000]).unwrap();
    assert_eq!(quick().fetch(&download, &bar).unwrap(), Fetched::Downloaded { bytes: bytes.len() as u64 - 1000, resumed: true });
    assert_eq!(std::fs::read(&dest).unwrap(), bytes);

    // A file that does not match its checksum is deleted, not kept under its name.
    let wrong = Download { checksum: Checksum::Sha256Prefix("00000000".into()), ..download.clone() };
    std::fs::remove_file(&dest).unwrap();
    let error = quick().fetch(&wrong, &bar).unwrap_err();
    assert!(matches!(error, DownloadError::Checksum { .. }), "{error}");
    assert!(error.to_string().contains(&sha256_hex(&bytes)) && error.to_string().contains("00000000"), "{error}");
    assert!(!dest.exists() && !partial_path(&dest).exists());

    // A missing file is a plain HTTP error, not retried.
    let before = server.behaviour.lock().unwrap().requests.len();
    let missing = Download { url: format!("{}/none.pth", server.base), ..download };
    assert!(matches!(quick().fetch(&missing, &bar).unwrap_err(), DownloadError::Status { status: 404, .. }));
    assert_eq!(server.behaviour.lock().unwrap().requests.len(), before + 1);
}

fn synthgen(args: &[&str], cache: &Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_synthgen")).args(args).env("XDG_CACHE_HOME", cache).output().unwrap()
}

#[test]
fn fetch_weights_refuses_a_corrupt_file_and_train_says_how_to_fetch() {
    // The server has torchvision's file name with other bytes: their SHA-256 cannot start with
    // the name's f37072fd, so the command fails and leaves nothing in the cache.
    let server = serve(|_| vec![("/models/resnet18-f37072fd.pth".into(), file_bytes())]);
    let cache = tempfile::tempdir().unwrap();
    let base = format!("{}/models/", server.base);
    let output = synthgen(&["model", "fetch-weights", "resnet18", "--base-url", &base], cache.path());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success());
    assert!(stderr.contains("resnet18-f37072fd.pth") && stderr.contains("f37072fd") && stderr.contains("deleted"), "{stderr}");
    let weights = cache.path().join("synthgen/weights");
    assert!(std::fs::read_dir(&weights).map_or(true, |d| d.count() == 0), "nothing may land in {}", weights.display());

    // `--pretrained imagenet` without the file names the command that fetches it.
    let output =
        synthgen(&["model", "train", "--data", "unused", "--out", "unused", "--pretrained", "imagenet", "--backbone", "resnet18"], cache.path());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success());
    assert!(stderr.contains("synthgen model fetch-weights resnet18"), "{stderr}");

    // A damaged file in the cache is refused, not loaded.
    std::fs::create_dir_all(&weights).unwrap();
    std::fs::write(weights.join("resnet18-f37072fd.pth"), b"not a checkpoint").unwrap();
    let output =
        synthgen(&["model", "train", "--data", "unused", "--out", "unused", "--pretrained", "imagenet", "--backbone", "resnet18"], cache.path());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success());
    assert!(stderr.contains("damaged") && stderr.contains("fetch-weights resnet18"), "{stderr}");
}

/// A small Radiance HDR image whose pixels are `value`.
fn hdr_bytes(value: f32) -> Vec<u8> {
    let mut bytes = Vec::new();
    image::codecs::hdr::HdrEncoder::new(&mut bytes).encode(&vec![image::Rgb([value, value / 2.0, 1.0]); 16 * 8], 16, 8).unwrap();
    bytes
}

fn md5_hex(bytes: &[u8]) -> String {
    use md5::Digest as _;
    md5::Md5::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// Poly Haven's API as the test server plays it: three maps, `gamma` listed with a wrong MD5.
fn poly_haven() -> (Server, Vec<(&'static str, Vec<u8>)>) {
    let maps: Vec<(&'static str, Vec<u8>)> = vec![("alpha", hdr_bytes(0.5)), ("beta", hdr_bytes(2.0)), ("gamma", hdr_bytes(8.0))];
    let served = maps.clone();
    let server = serve(move |base| {
        let listing = |only: Option<&str>| {
            let entries: serde_json::Map<String, serde_json::Value> = served
                .iter()
                .map(|(id, _)| (id.to_string(), if *id == "gamma" { "indoor" } else { "outdoor" }))
                .filter(|(_, category)| only.is_none_or(|o| o == *category))
                .map(|(id, category)| (id.clone(), serde_json::json!({ "name": id.to_uppercase(), "type": 0, "authors": { "A. Photographer": "All" }, "categories": [category] })))
                .collect();
            serde_json::to_vec(&entries).unwrap()
        };
        let mut files = vec![("/assets?t=hdris".to_owned(), listing(None)), ("/assets?t=hdris&c=outdoor".to_owned(), listing(Some("outdoor")))];
        for (id, bytes) in &served {
            let md5 = if *id == "gamma" { "0".repeat(32) } else { md5_hex(bytes) };
            let entry = serde_json::json!({ "url": format!("{base}/dl/{id}_1k.hdr"), "md5": md5, "size": bytes.len() });
            let answer = serde_json::json!({ "hdri": { "1k": { "hdr": entry, "exr": entry } }, "tonemapped": entry });
            files.push((format!("/files/{id}"), serde_json::to_vec(&answer).unwrap()));
            files.push((format!("/dl/{id}_1k.hdr"), bytes.clone()));
        }
        files
    });
    (server, maps)
}

#[test]
fn hdri_fetch_verifies_records_resumes_and_names_what_failed() {
    let (server, maps) = poly_haven();
    let cache = tempfile::tempdir().unwrap();
    let out = cache.path().join("maps");
    let fetch_at = |resolution: &str, extra: &[&str]| {
        let mut args = vec!["hdri", "fetch", "--resolution", resolution, "--format", "hdr", "--api", &server.base, "--out", out.to_str().unwrap()];
        args.extend_from_slice(extra);
        synthgen(&args, cache.path())
    };
    let fetch = |extra: &[&str]| fetch_at("1k", extra);
    let downloads = || server.behaviour.lock().unwrap().requests.iter().filter(|(path, _)| path.starts_with("/dl/")).count();

    // The API answers 503 once (retried); gamma's file does not match its MD5: the others land,
    // gamma is named and never lands under its name, and the run fails.
    server.behaviour.lock().unwrap().unavailable = 1;
    let output = fetch(&[]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success(), "{stderr}");
    assert!(stderr.contains("failed: gamma") && stderr.contains("MD5 00000000") && stderr.contains("1 of the maps failed"), "{stderr}");
    for (id, bytes) in &maps[..2] {
        assert_eq!(&std::fs::read(out.join(format!("{id}_1k.hdr"))).unwrap(), bytes, "{id}");
    }
    let names: Vec<String> = std::fs::read_dir(&out).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    assert!(!names.iter().any(|n| n.contains("gamma")), "{names:?}");
    assert!(server.behaviour.lock().unwrap().user_agents.iter().all(|ua| ua.starts_with("synthgen/")));

    // The record says where each map came from, under which licence.
    let record: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("polyhaven.json")).unwrap()).unwrap();
    let alpha = &record["alpha_1k.hdr"];
    assert_eq!(alpha["id"], "alpha");
    assert_eq!(alpha["name"], "ALPHA");
    assert_eq!(alpha["licence"], "CC0-1.0");
    assert_eq!(alpha["source"], "https://polyhaven.com/a/alpha");
    assert_eq!(alpha["authors"]["A. Photographer"], "All");
    assert_eq!(alpha["md5"], md5_hex(&maps[0].1));
    assert!(record.get("gamma_1k.hdr").is_none(), "{record}");

    // A second run of the maps that landed downloads nothing; a category selects by the API.
    let before = downloads();
    let output = fetch(&["--category", "outdoor"]);
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    assert!(stdout.contains("0 maps downloaded") && stdout.contains("2 already present"), "{stdout}");
    assert_eq!(downloads(), before);
    let output = fetch(&["--count", "1"]);
    assert!(output.status.success() && String::from_utf8_lossy(&output.stdout).contains("1 already present"));

    // The maps are what `render --hdri-dir` takes.
    let library = synthgen::render::hdri::HdriLibrary::new(false, std::slice::from_ref(&out)).unwrap();
    assert_eq!(library.ids(), ["maps/alpha_1k", "maps/beta_1k"]);

    // A resolution the maps do not have is named with what they have.
    let output = fetch_at("8k", &["--count", "1"]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success() && stderr.contains("has no 8k hdr file (it has: 1k exr, 1k hdr)"), "{stderr}");

    // A damaged record is named as the record, not taken for an API answer.
    std::fs::write(out.join("polyhaven.json"), "{").unwrap();
    let output = fetch(&["--count", "1"]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success() && stderr.contains("polyhaven.json: not a record of fetched maps"), "{stderr}");
}
