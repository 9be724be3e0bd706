//! Library errors as the Python exceptions a user expects, carrying the message the `vapo`
//! command prints: a missing file is FileNotFoundError (an unreadable one PermissionError or
//! OSError), everything else a user passed in (a config key, an action, a corrupt file) is
//! ValueError.

use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyPermissionError, PyValueError};
use pyo3::PyErr;
use std::error::Error;
use std::io::ErrorKind;

pub fn to_py_err(err: &(dyn Error + 'static)) -> PyErr {
    let message = err.to_string();
    let mut cause: Option<&(dyn Error + 'static)> = Some(err);
    while let Some(e) = cause {
        if let Some(io) = e.downcast_ref::<std::io::Error>() {
            return match io.kind() {
                ErrorKind::NotFound => PyFileNotFoundError::new_err(message),
                ErrorKind::PermissionDenied => PyPermissionError::new_err(message),
                _ => PyOSError::new_err(message),
            };
        }
        cause = e.source();
    }
    PyValueError::new_err(message)
}

/// `?` on library results in functions returning `PyResult`.
pub trait IntoPyResult<T> {
    fn py(self) -> Result<T, PyErr>;
}

impl<T, E: Error + 'static> IntoPyResult<T> for Result<T, E> {
    fn py(self) -> Result<T, PyErr> {
        self.map_err(|e| to_py_err(&e))
    }
}
