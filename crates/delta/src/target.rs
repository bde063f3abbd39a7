//! Where a Delta lake lives: a local directory or a bucket, and the object store that reaches it.

use std::sync::Arc;

use deltalake_core::logstore::{logstore_factories, LogStoreRef};
use deltalake_core::{DeltaTable, DeltaTableBuilder};
use object_store::ObjectStore;
use url::Url;

use crate::DeltaError;

/// A Delta lake's location: every lake table is the Delta table `<base>/<table>/`.
#[derive(Clone)]
pub struct DeltaTarget {
    /// The target as the user gave it, for messages.
    spelled: String,
    /// The lake's URL, ending in `/`.
    base: Url,
    /// The store at the root of the bucket (or of the file system).
    store: Arc<dyn ObjectStore>,
}

impl std::fmt::Debug for DeltaTarget {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DeltaTarget").field("base", &self.base.as_str()).finish()
    }
}

impl DeltaTarget {
    /// Parses a local path or a URL (`file://`, `s3://`, `gs://`, `az://`, `abfss://`) and builds
    /// the store that reaches it.
    ///
    /// Credentials, region and endpoint come from each cloud's standard environment variables
    /// (`AWS_ACCESS_KEY_ID`, `AWS_REGION`, `AWS_ENDPOINT_URL`, `GOOGLE_APPLICATION_CREDENTIALS`,
    /// `AZURE_STORAGE_ACCOUNT_NAME`, ...), as object_store's `from_env` builders read them. A
    /// cloud this build has no feature for is an error that names the feature.
    pub fn parse(spelled: &str) -> Result<DeltaTarget, DeltaError> {
        let fail = |message: String| DeltaError::Target { target: spelled.to_string(), message };
        let mut base = if spelled.contains("://") {
            Url::parse(spelled).map_err(|e| fail(format!("not a URL: {e}")))?
        } else {
            let path = std::path::absolute(spelled).map_err(|e| fail(format!("not a usable path: {e}")))?;
            Url::from_directory_path(&path).map_err(|()| fail("not an absolute path".into()))?
        };
        if !base.path().ends_with('/') {
            let path = format!("{}/", base.path());
            base.set_path(&path);
        }
        let store = store_for(&base).map_err(fail)?;
        // Commits go through delta-rs' default log store: `put` with `If-None-Match: *` for each
        // log entry, which S3, GCS, Azure and the local file system all honour. delta-rs
        // registers it for file:// only; the other schemes get the same one.
        let factories = logstore_factories();
        if let Some(default) = factories.get(&Url::parse("file://").map_err(|e| fail(e.to_string()))?).map(|f| f.value().clone()) {
            let scheme = Url::parse(&format!("{}://", base.scheme())).map_err(|e| fail(e.to_string()))?;
            factories.entry(scheme).or_insert(default);
        }
        Ok(DeltaTarget { spelled: spelled.to_string(), base, store })
    }

    /// The target as given.
    pub fn spelled(&self) -> &str {
        &self.spelled
    }

    /// The lake's URL (ending in `/`).
    pub fn url(&self) -> &Url {
        &self.base
    }

    /// The URL of one table's Delta table.
    pub fn table_url(&self, table: &str) -> Result<Url, DeltaError> {
        self.base.join(&format!("{table}/")).map_err(|e| DeltaError::Target { target: self.spelled.clone(), message: format!("table {table}: {e}") })
    }

    /// The table's object path in the store: where its part files go.
    pub(crate) fn object_path(&self, table: &str, file: &str) -> Result<object_store::path::Path, DeltaError> {
        let url = self.table_url(table)?.join(file).map_err(|e| DeltaError::Target { target: self.spelled.clone(), message: e.to_string() })?;
        object_store::path::Path::from_url_path(url.path()).map_err(|e| DeltaError::Store { path: url.to_string(), source: e.into() })
    }

    /// The store at the root of the bucket.
    pub(crate) fn store(&self) -> &Arc<dyn ObjectStore> {
        &self.store
    }

    /// One table, not yet loaded.
    pub(crate) fn table(&self, table: &str) -> Result<DeltaTable, DeltaError> {
        let url = self.table_url(table)?;
        let wrap = |source| DeltaError::Delta { table: url.to_string(), source };
        Ok(DeltaTableBuilder::from_url(url.clone()).map_err(wrap)?.with_storage_backend(self.store.clone(), url.clone()).build().map_err(wrap)?)
    }

    /// One table, loaded at its newest version (`None` if it has no log yet) or at `version`.
    pub(crate) async fn load(&self, table: &str, version: Option<u64>) -> Result<Option<DeltaTable>, DeltaError> {
        let mut t = self.table(table)?;
        let wrap = |source| DeltaError::Delta { table: t_url(&t), source };
        if !t.verify_deltatable_existence().await.map_err(wrap)? {
            return Ok(None);
        }
        let loaded = match version {
            None => t.load().await,
            Some(v) => t.load_version(v).await,
        };
        loaded.map_err(|source| DeltaError::Delta { table: t_url(&t), source })?;
        Ok(Some(t))
    }

    /// The log store of one table.
    pub(crate) fn log_store(&self, table: &str) -> Result<LogStoreRef, DeltaError> {
        Ok(self.table(table)?.log_store())
    }
}

fn t_url(t: &DeltaTable) -> String {
    t.table_url().to_string()
}

/// The object store for `url`'s scheme, rooted at the bucket.
fn store_for(url: &Url) -> Result<Arc<dyn ObjectStore>, String> {
    match url.scheme() {
        "file" => Ok(Arc::new(object_store::local::LocalFileSystem::new())),
        "s3" | "s3a" => s3(url),
        "gs" => gcs(url),
        "az" | "abfs" | "abfss" | "azure" => azure(url),
        other => Err(format!("unknown scheme {other}://: use a local path, file://, s3://, gs:// or az://")),
    }
}

#[cfg(feature = "s3")]
fn s3(url: &Url) -> Result<Arc<dyn ObjectStore>, String> {
    let store = object_store::aws::AmazonS3Builder::from_env().with_url(url.as_str()).build().map_err(|e| e.to_string())?;
    Ok(Arc::new(store))
}

#[cfg(not(feature = "s3"))]
fn s3(_: &Url) -> Result<Arc<dyn ObjectStore>, String> {
    Err("this motionlake was built without S3 support: build it with `--features delta-s3`".into())
}

#[cfg(feature = "gcs")]
fn gcs(url: &Url) -> Result<Arc<dyn ObjectStore>, String> {
    let store = object_store::gcp::GoogleCloudStorageBuilder::from_env().with_url(url.as_str()).build().map_err(|e| e.to_string())?;
    Ok(Arc::new(store))
}

#[cfg(not(feature = "gcs"))]
fn gcs(_: &Url) -> Result<Arc<dyn ObjectStore>, String> {
    Err("this motionlake was built without Google Cloud Storage support: build it with `--features delta-gcs`".into())
}

#[cfg(feature = "azure")]
fn azure(url: &Url) -> Result<Arc<dyn ObjectStore>, String> {
    let store = object_store::azure::MicrosoftAzureBuilder::from_env().with_url(url.as_str()).build().map_err(|e| e.to_string())?;
    Ok(Arc::new(store))
}

#[cfg(not(feature = "azure"))]
fn azure(_: &Url) -> Result<Arc<dyn ObjectStore>, String> {
    Err("this motionlake was built without Azure support: build it with `--features delta-azure`".into())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_local_path_becomes_a_directory_url_and_tables_sit_under_it() {
        let dir = tempfile::tempdir().unwrap();
        let t = DeltaTarget::parse(&dir.path().join("delta").to_string_lossy()).unwrap();
        assert_eq!(t.url().scheme(), "file");
        assert!(t.url().as_str().ends_with("/delta/"));
        assert!(t.table_url("frames").unwrap().as_str().ends_with("/delta/frames/"));
    }

    #[test]
    fn an_unknown_scheme_is_refused_with_the_choices() {
        let e = DeltaTarget::parse("ftp://host/lake").unwrap_err().to_string();
        assert!(e.contains("ftp://host/lake") && e.contains("s3://"), "{e}");
    }
}
