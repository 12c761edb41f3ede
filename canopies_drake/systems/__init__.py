"""The layers of Figure 2 as Drake systems."""


class SharedWhenCopied:
    """Mixin for an abstract-state value that is replaced, never mutated, and owns its arrays:
    a copy of it is the value itself. The simulator copies the whole state at every plant step
    (the plant's unrestricted update), which would otherwise deep-copy the value each time."""

    __slots__ = ()

    def __copy__(self):
        return self

    def __deepcopy__(self, memo):
        return self
