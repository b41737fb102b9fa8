"""Errors that the command-line tools report as one clear line and a non-zero exit code."""


class VivaError(Exception):
    """A user-facing error: bad input, a missing file, an impossible setting."""


class SourceError(VivaError):
    """A source file that cannot be converted; the message names the file and the problem."""

    def __init__(self, path, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")

    def __reduce__(self):  # picklable: it crosses process boundaries (worker pools, datatrove tasks)
        return (type(self), (self.path, self.problem))
