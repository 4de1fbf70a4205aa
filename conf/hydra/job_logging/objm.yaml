# Console logging on objm's stderr console (rich on a terminal, beside the progress display),
# and run.log in the run directory, one name for every command (objm.runs.runlog says what it holds).
version: 1
formatters:
  plain:
    format: "[%(asctime)s][%(name)s][%(levelname)s] %(message)s"
  console:
    format: "%(message)s"
filters:
  # The command line and the stage summary go to run.log only (the console shows them already).
  not_file_only:
    (): objm.runs.runlog.ConsoleFilter
  # objm's records at INFO and above, other libraries' at WARNING and above.
  run_log:
    (): objm.runs.runlog.FileFilter
handlers:
  console:
    # rich on a terminal, plain "warning: …" lines elsewhere (a pipe, a log, CI)
    (): objm.runs.runlog.console_handler
    formatter: console
    show_path: false
    rich_tracebacks: false
    filters: [not_file_only]
  file:
    class: logging.FileHandler
    formatter: plain
    filename: ${hydra.runtime.output_dir}/run.log
    filters: [run_log]
root:
  level: INFO
  handlers: [console, file]
loggers:
  PIL:
    level: WARNING
  matplotlib:
    level: WARNING
disable_existing_loggers: false
