"""Named views into the state arrays of the compiled kernels (the legs' state as columns of one array)."""


class Column:
    """A class attribute naming column ``column`` (or ``width`` columns from it) of the instance's array
    ``array``: reading gives a view, assigning writes into the state array. ``dtype``: view type (bool over
    int8 flags)."""

    def __init__(self, array, column, width=None, dtype=None):
        self.array, self.column, self.width, self.dtype = array, column, width, dtype

    def __get__(self, obj, owner=None):
        if obj is None:
            return self
        a = getattr(obj, self.array)
        v = a[..., self.column] if self.width is None else a[..., self.column:self.column + self.width]
        return v.view(self.dtype) if self.dtype is not None else v

    def __set__(self, obj, value):
        self.__get__(obj)[...] = value
