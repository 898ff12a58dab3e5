# proto: added by its issue (see docs/architecture.md).
