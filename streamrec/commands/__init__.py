"""The implementations of the ``streamrec`` subcommands, by kind.

:mod:`streamrec.cli` parses the command line and calls them: those of
:mod:`~streamrec.commands.offline` work on recordings and models on disk (synth, segment,
labels, skeletons, train, recognize, evaluate, plot), those of
:mod:`~streamrec.commands.live` on live streams (run, demo). Each imports its heavy
modules (numpy, numba, the live pipeline) when it runs, so that ``streamrec --help`` stays
quick.
"""
