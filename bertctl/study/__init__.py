"""The study database: storage, Optuna study helpers, bertctl's own tables, evaluation episodes."""
