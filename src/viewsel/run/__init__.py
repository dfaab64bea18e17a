"""Running stages: the registry, the runner, provenance (manifests and freshness), executors, the run folder's lock."""
