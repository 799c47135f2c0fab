//! Root package: owns the integration tests in `tests/`.
