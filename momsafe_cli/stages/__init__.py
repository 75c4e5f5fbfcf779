"""The pipeline's stages, one library function each, called by the CLI and the runner alike.

=========== ============================================ ==========================
stage       function                                     CLI command
=========== ============================================ ==========================
ingest      :func:`momsafe_cli.stages.ingest.ingest`     ``momsafe ingest``
fit         :func:`momsafe_cli.stages.fit.fit`           ``momsafe fit``
criteria    :func:`momsafe_cli.stages.criteria.criteria` ``momsafe criteria``
simulate    :func:`momsafe_cli.stages.simulate.simulate` ``momsafe simulate``
sweep       :func:`momsafe_cli.stages.sweep.sweep_chunk` (pipeline ``[sweep]``)
report      :func:`momsafe_cli.report.build.build_report` ``momsafe report``
=========== ============================================ ==========================

Each stage takes plain inputs (paths, numbers, names), writes its outputs atomically and
returns a result object; the runner adds only planning, caching and execution, a command only
parsing and printing.  A stage's cache fingerprint is the source of every momsafe module its
function reaches (:mod:`momsafe_cli.pipeline.sources`), so this package's ``__init__`` imports
nothing: it would otherwise put every stage's code into every stage's key.
"""
