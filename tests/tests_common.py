"""Constants shared by test modules (importable because pytest puts tests/ on sys.path via rootdir conftest)."""
FIXTURE_VERSION = "v1.0-fixture"
