"""The command line's exit statuses (the README lists them): the one place they are defined,
so that the commands and the parser import them without importing each other."""

#: `detc check`: the certificate's reading does not certify the scenario (or does not cover it)
EXIT_NOT_CERTIFIED = 1
#: bad input (a scenario, an option): one line ``error: ...``, nothing written
EXIT_CONFIG = 2
#: an integration diverged
EXIT_DIVERGED = 3
#: a robot run stopped early (it has said why and where its partial results are)
EXIT_STOPPED = 4
#: a dependency is missing (named, with the command that installs it)
EXIT_DEPENDENCY = 5
# interrupted: 128 + the signal (controllers.interrupt.Interrupted.exit_code)
