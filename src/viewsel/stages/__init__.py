"""One module per CLI stage command, each with run(target, cfg, console) returning its StageResult."""
