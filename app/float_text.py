"""Python's ``repr`` of doubles, compiled: the cue CSV's numbers written by numba, in blocks.

``repr`` writes the shortest decimal that reads back as the same double (of several, the nearest
to it). :func:`shortest_decimal` finds those digits by Ryu (Ulf Adams, "Ryu: fast float-to-string
conversion", PLDI 2018): the double's rounding interval scaled by a power of ten in 128-bit fixed
point (:func:`_mul_shift_all`, from 64-bit halves: numba has no 128-bit integer), then digits dropped
while the interval still holds a shorter decimal. :func:`put_repr` lays the digits out as CPython
does (``float_repr_style`` "short"): positional from 1e-4 up to 1e16, else ``d.ddde±XX``; ``0.0``,
``-0.0``, ``inf``, ``nan``. :func:`table_bytes` writes a table of such numbers, integers and short
names as CSV lines.

The functions are plain Python; :func:`compiled` hands them to numba (cached on disk with the
compiled chain) or gives None where numba is missing or fails.
``tests/test_float_text.py`` holds the compiled text equal to ``repr`` on random bit patterns of
every exponent and on the awkward cases (subnormals, powers of ten and two, the largest double).
"""

from __future__ import annotations

import numpy as np

#: columns of :func:`table_bytes`: a float (``repr``), an integer, a name (its code in the table)
KIND_FLOAT, KIND_INT, KIND_NAME = 0, 1, 2

_POW5_BITS = 125  # the bits of each power of five (or its inverse) in the tables
_M64 = (1 << 64) - 1


def _pow5_tables() -> tuple[np.ndarray, np.ndarray]:
    """5^i (i < 326) to its top 125 bits, and 2^(len(5^i) - 1 + 125) / 5^i + 1 (i < 342), each as
    (low, high) 64-bit words: Ryu's multipliers for the negative and positive binary exponents."""
    pos = np.zeros((326, 2), dtype=np.uint64)
    inv = np.zeros((342, 2), dtype=np.uint64)
    for i in range(342):
        p = 5**i
        bits = p.bit_length()
        if i < 326:
            v = p >> (bits - _POW5_BITS) if bits >= _POW5_BITS else p << (_POW5_BITS - bits)
            pos[i, 0], pos[i, 1] = v & _M64, v >> 64
        v = (1 << (bits - 1 + _POW5_BITS)) // p + 1
        inv[i, 0], inv[i, 1] = v & _M64, v >> 64
    return pos, inv


POW5, POW5_INV = _pow5_tables()

_U32 = np.uint64(0xFFFFFFFF)
_S32 = np.uint64(32)
_ONE = np.uint64(1)
_TWO = np.uint64(2)
_FOUR = np.uint64(4)
_FIVE = np.uint64(5)
_TEN = np.uint64(10)
_HUNDRED = np.uint64(100)
_ZERO = np.uint64(0)


def _umul128(a, b):
    """``a * b`` (two uint64) as its (low, high) 64-bit words."""
    a_lo, a_hi = a & _U32, a >> _S32
    b_lo, b_hi = b & _U32, b >> _S32
    b00 = a_lo * b_lo
    b01 = a_lo * b_hi
    b10 = a_hi * b_lo
    b11 = a_hi * b_hi
    mid1 = b10 + (b00 >> _S32)
    mid2 = b01 + (mid1 & _U32)
    high = b11 + (mid1 >> _S32) + (mid2 >> _S32)
    low = (mid2 << _S32) | (b00 & _U32)
    return low, high


def _shift_right(mid, high, s: int):
    """``(high:mid) >> s`` (0 < s < 64) as uint64: the low word of the shifted 128 bits."""
    k = np.uint64(s)
    return (mid >> k) | (high << (np.uint64(64) - k))


def _mul_shift_all(m2, mul_lo, mul_hi, j: int, mm_shift):
    """Ryu's three scaled bounds: ``(4 m2 + d) * mul >> j`` for d = 0, 2 and -1 - ``mm_shift``
    (``mul``: 128 bits as two uint64; 66 < j < 128), as (vr, vp, vm). One product ``P = m2 * mul``
    in 192 bits (low, mid, high words), then 4P, 2P + mul, 2P - mul or 4P - mul: two 64x64
    multiplications in place of six."""
    lo0, hi0 = _umul128(m2, mul_lo)
    lo2, hi2 = _umul128(m2, mul_hi)
    lo = lo0
    mid = hi0 + lo2
    high = hi2 + (_ONE if mid < hi0 else _ZERO)
    vr = _shift_right(mid, high, j - 66)  # P >> (j - 2)
    # 2P
    lo_2 = lo << _ONE
    mid_2 = (mid << _ONE) | (lo >> np.uint64(63))
    high_2 = (high << _ONE) | (mid >> np.uint64(63))
    # 2P + mul, >> (j - 1)
    lo_p = lo_2 + mul_lo
    c = _ONE if lo_p < lo_2 else _ZERO
    mid_p = mid_2 + mul_hi + c
    c = _ONE if (mid_p < mid_2 or (c == _ONE and mid_p == mid_2)) else _ZERO
    vp = _shift_right(mid_p, high_2 + c, j - 65)
    if mm_shift == _ONE:  # 2P - mul, >> (j - 1)
        lo_m = lo_2 - mul_lo
        b = _ONE if lo_m > lo_2 else _ZERO
        mid_m = mid_2 - mul_hi - b
        b = _ONE if (mid_m > mid_2 or (b == _ONE and mid_m == mid_2)) else _ZERO
        vm = _shift_right(mid_m, high_2 - b, j - 65)
    else:  # 4P - mul, >> j
        lo_4 = lo_2 << _ONE
        mid_4 = (mid_2 << _ONE) | (lo_2 >> np.uint64(63))
        high_4 = (high_2 << _ONE) | (mid_2 >> np.uint64(63))
        lo_m = lo_4 - mul_lo
        b = _ONE if lo_m > lo_4 else _ZERO
        mid_m = mid_4 - mul_hi - b
        b = _ONE if (mid_m > mid_4 or (b == _ONE and mid_m == mid_4)) else _ZERO
        vm = _shift_right(mid_m, high_4 - b, j - 64)
    return vr, vp, vm


def _pow5_factor(v) -> int:
    """How many times 5 divides ``v`` (a uint64 above 0)."""
    count = 0
    while v % _FIVE == _ZERO:
        v //= _FIVE
        count += 1
    return count


def _pow5_bits(e: int) -> int:
    """ceil(log2(5^e)) for 0 < e < 3529 (1 at e = 0)."""
    return ((e * 1217359) >> 19) + 1


def _log10_pow2(e: int) -> int:
    """floor(log10(2^e)) for 0 <= e < 1651."""
    return (e * 78913) >> 18


def _log10_pow5(e: int) -> int:
    """floor(log10(5^e)) for 0 <= e < 2621."""
    return (e * 732923) >> 20


def shortest_decimal(mantissa, exponent: int, pos, inv):
    """The shortest decimal ``digits * 10^e`` that reads back as the finite, non-zero double of
    ``mantissa`` (its 52 stored bits, uint64) and ``exponent`` (its 11 biased bits); of several,
    the nearest (halfway: the even one). ``pos``, ``inv``: :data:`POW5`, :data:`POW5_INV`.
    Returns (digits as uint64, e)."""
    if exponent == 0:
        e2 = 1 - 1023 - 52 - 2
        m2 = mantissa
    else:
        e2 = exponent - 1023 - 52 - 2
        m2 = (_ONE << np.uint64(52)) | mantissa
    even = (m2 & _ONE) == _ZERO
    mv = _FOUR * m2
    mm_shift = _ONE if (mantissa != _ZERO or exponent <= 1) else _ZERO
    vm_trailing_zeros = False
    vr_trailing_zeros = False
    if e2 >= 0:
        q = _log10_pow2(e2) - (1 if e2 > 3 else 0)
        e10 = q
        k = _POW5_BITS + _pow5_bits(q) - 1
        j = -e2 + q + k
        vr, vp, vm = _mul_shift_all(m2, inv[q, 0], inv[q, 1], j, mm_shift)
        if q <= 21:
            if mv % _FIVE == _ZERO:
                vr_trailing_zeros = _pow5_factor(mv) >= q
            elif even:
                vm_trailing_zeros = _pow5_factor(mv - _ONE - mm_shift) >= q
            elif _pow5_factor(mv + _TWO) >= q:
                vp -= _ONE
    else:
        q = _log10_pow5(-e2) - (1 if -e2 > 1 else 0)
        e10 = q + e2
        i = -e2 - q
        k = _pow5_bits(i) - _POW5_BITS
        j = q - k
        vr, vp, vm = _mul_shift_all(m2, pos[i, 0], pos[i, 1], j, mm_shift)
        if q <= 1:
            vr_trailing_zeros = True
            if even:
                vm_trailing_zeros = mm_shift == _ONE
            else:
                vp -= _ONE
        elif q < 63:
            vr_trailing_zeros = (mv & ((_ONE << np.uint64(q)) - _ONE)) == _ZERO
    digits, removed = _shortest_in(vr, vp, vm, vm_trailing_zeros, vr_trailing_zeros, even)
    return digits, e10 + removed


def _shortest_in(vr, vp, vm, vm_trailing_zeros: bool, vr_trailing_zeros: bool, even: bool):
    """Ryu's last step: the fewest digits of a number in the interval (vm, vp) (its ends in too
    when ``even``), rounded as ``vr`` (the scaled double) rounds; (digits, how many removed)."""
    removed = 0
    last = _ZERO
    if vm_trailing_zeros or vr_trailing_zeros:  # the rare general case
        while vp // _TEN > vm // _TEN:
            vm_trailing_zeros = vm_trailing_zeros and vm % _TEN == _ZERO
            vr_trailing_zeros = vr_trailing_zeros and last == _ZERO
            last = vr % _TEN
            vr //= _TEN
            vp //= _TEN
            vm //= _TEN
            removed += 1
        if vm_trailing_zeros:
            while vm % _TEN == _ZERO:
                vr_trailing_zeros = vr_trailing_zeros and last == _ZERO
                last = vr % _TEN
                vr //= _TEN
                vp //= _TEN
                vm //= _TEN
                removed += 1
        if vr_trailing_zeros and last == _FIVE and vr % _TWO == _ZERO:
            last = np.uint64(4)  # exactly halfway: round to even
        up = (vr == vm and (not even or not vm_trailing_zeros)) or last >= _FIVE
    else:  # the common case: no trailing zeros to track
        up = False
        if vp // _HUNDRED > vm // _HUNDRED:
            up = vr % _HUNDRED >= np.uint64(50)
            vr //= _HUNDRED
            vp //= _HUNDRED
            vm //= _HUNDRED
            removed += 2
        while vp // _TEN > vm // _TEN:
            up = vr % _TEN >= _FIVE
            vr //= _TEN
            vp //= _TEN
            vm //= _TEN
            removed += 1
        up = up or vr == vm
    return vr + (_ONE if up else _ZERO), removed


def _put_text(out, at: int, text) -> int:
    for c in text:
        out[at] = c
        at += 1
    return at


def put_int(out, at: int, v: int) -> int:
    """``str(v)`` of an int64 (not its least) into the uint8 array ``out`` from ``at``; returns the end."""
    if v < 0:
        out[at] = 45  # '-'
        at += 1
        v = -v
    u = np.uint64(v)
    n = 1
    while n < 20 and u >= _POW10[n]:
        n += 1
    return _put_digits(out, at, u, n)


#: the ASCII of 00, 01, ..., 99, two bytes each
_PAIRS = np.frombuffer("".join(f"{i:02d}" for i in range(100)).encode(), dtype=np.uint8).copy()
#: 10^k as uint64, k < 20
_POW10 = np.array([10**k for k in range(20)], dtype=np.uint64)


_U48 = np.uint64(48)
_F48 = np.uint64((1 << 48) - 1)
_E8 = np.uint64(10**8)
_E16 = np.uint64(10**16)


def _put_8(out, at: int, v, count: int) -> None:
    """The last ``count`` (<= 8) of the eight decimal digits of ``v`` (uint64 below 10^8, leading
    zeros too) into ``out`` from ``at``. Fewer than eight: two at a time from the last (divisions
    by a constant). All eight: two at a time by a multiply each (James Anhalt's method):
    ``v * ceil(2^48 / 10^6)`` holds the first two digits above a 48-bit fraction, and the
    fraction times 100 the next two; its excess, below 0.3 * 2^-48 per unit of ``v``, stays under
    a last digit's unit, so every ``v`` below 10^8 comes out exact."""
    if count == 8:  # the usual case, unrolled
        y = v * np.uint64(281474977)
        d = int(y >> _U48)
        out[at] = _PAIRS[2 * d]
        out[at + 1] = _PAIRS[2 * d + 1]
        y = (y & _F48) * _HUNDRED
        d = int(y >> _U48)
        out[at + 2] = _PAIRS[2 * d]
        out[at + 3] = _PAIRS[2 * d + 1]
        y = (y & _F48) * _HUNDRED
        d = int(y >> _U48)
        out[at + 4] = _PAIRS[2 * d]
        out[at + 5] = _PAIRS[2 * d + 1]
        y = (y & _F48) * _HUNDRED
        d = int(y >> _U48)
        out[at + 6] = _PAIRS[2 * d]
        out[at + 7] = _PAIRS[2 * d + 1]
        return
    end = at + count  # fewer: two at a time from the last, by divisions by a constant
    while end - at >= 2:
        q = v // _HUNDRED
        d = int(v - q * _HUNDRED)
        out[end - 2] = _PAIRS[2 * d]
        out[end - 1] = _PAIRS[2 * d + 1]
        v = q
        end -= 2
    if end > at:
        out[at] = 48 + int(v % _TEN)


def _put_digits(out, at: int, v, width: int) -> int:
    """The ``width`` (<= 24) lowest decimal digits of ``v`` (uint64; leading zeros too) into ``out``
    from ``at``; returns the end."""
    if width > 16:
        top = v // _E16
        v -= top * _E16
        _put_8(out, at, top, width - 16)
        at += width - 16
        width = 16
    if width > 8:
        high = v // _E8
        _put_8(out, at, high, width - 8)
        at += width - 8
        v -= high * _E8
        width = 8
    _put_8(out, at, v, width)
    return at + width


def put_repr(out, at: int, x: float, pos, inv) -> int:
    """``repr(x)`` (ASCII) into the uint8 array ``out`` from ``at`` (room for 24 bytes); returns
    the end. ``pos``, ``inv``: :data:`POW5`, :data:`POW5_INV`."""
    bits = np.float64(x).view(np.uint64)
    mantissa = bits & np.uint64((1 << 52) - 1)
    exponent = int((bits >> np.uint64(52)) & np.uint64(0x7FF))
    negative = (bits >> np.uint64(63)) != _ZERO
    if exponent == 0x7FF:
        if mantissa != _ZERO:
            return _put_text(out, at, b"nan")
        if negative:
            out[at] = 45
            at += 1
        return _put_text(out, at, b"inf")
    if negative:
        out[at] = 45  # '-'
        at += 1
    if exponent == 0 and mantissa == _ZERO:
        return _put_text(out, at, b"0.0")
    digits, e = shortest_decimal(mantissa, exponent, pos, inv)
    while digits % _TEN == _ZERO:
        digits //= _TEN
        e += 1
    n = 17
    while n > 1 and digits < _POW10[n - 1]:
        n -= 1
    point = e + n  # the decimal point after this many digits
    if point <= -4 or point > 16:  # d.ddde-XX, d.ddde+XX: the digits one place on, the first moved back
        end = _put_digits(out, at + 1, digits, n)
        out[at] = out[at + 1]
        at += 1
        if n > 1:
            out[at] = 46  # '.'
            at = end
        out[at] = 101  # 'e'
        x10 = point - 1
        out[at + 1] = 45 if x10 < 0 else 43
        x10 = abs(x10)
        return _put_digits(out, at + 2, np.uint64(x10), 3 if x10 >= 100 else 2)
    if point <= 0:  # 0.000ddd
        out[at] = 48
        out[at + 1] = 46
        at += 2
        for k in range(-point):
            out[at + k] = 48
        return _put_digits(out, at - point, digits, n)
    if point >= n:  # ddd000.0
        at = _put_digits(out, at, digits, n)
        for k in range(point - n):
            out[at + k] = 48
        at += point - n
        out[at] = 46
        out[at + 1] = 48
        return at + 2
    end = _put_digits(out, at + 1, digits, n)  # ddd.ddd: the digits one place on, the whole part moved back
    for k in range(point):
        out[at + k] = out[at + k + 1]
    out[at + point] = 46
    return end


def table_bytes(numbers, kinds, names, name_ends, pos, inv):
    """The CSV lines of a table (``numbers``: float64 (rows, columns)) as a uint8 array: column
    ``c`` as ``repr`` (``kinds[c]`` :data:`KIND_FLOAT`), as an integer (:data:`KIND_INT`) or as
    the name its value codes for (:data:`KIND_NAME`: name ``i`` is
    ``names[name_ends[i - 1]:name_ends[i]]``, bytes as uint8; ValueError for a code outside
    them). Commas between, a newline after each row. A float with the same 64 bits as the one
    of an earlier column of its row (:func:`same_columns`) has its text copied from there."""
    rows, columns = numbers.shape
    longest = 0
    start = 0
    for i in range(name_ends.shape[0]):
        longest = max(longest, name_ends[i] - start)
        start = name_ends[i]
    out = np.empty(rows * columns * (max(24, longest) + 1), dtype=np.uint8)
    bits = numbers.view(np.uint64)
    same = same_columns(bits, kinds)
    starts = np.zeros(columns, dtype=np.int64)  # where each column's text begins in the row
    at = 0
    for r in range(rows):
        for c in range(columns):
            kind = kinds[c]
            starts[c] = at
            if kind == 0:
                k = same[c]
                if k >= 0 and bits[r, c] == bits[r, k]:  # the same double: the same text
                    first = starts[k]
                    length = starts[k + 1] - 1 - first  # column k's text, up to its comma
                    for b in range(length):
                        out[at + b] = out[first + b]
                    at += length
                else:
                    at = put_repr(out, at, numbers[r, c], pos, inv)
            elif kind == 1:
                at = put_int(out, at, int(numbers[r, c]))
            else:
                code = int(numbers[r, c])
                if code < 0 or code >= name_ends.shape[0]:
                    raise ValueError("a name's code outside the table")
                first = 0 if code == 0 else name_ends[code - 1]
                for b in range(first, name_ends[code]):
                    out[at] = names[b]
                    at += 1
            out[at] = 44 if c < columns - 1 else 10
            at += 1
    return out[:at]


def same_columns(bits, kinds):
    """For each float column (:data:`KIND_FLOAT`) of a table (``bits``: its numbers' 64 bits,
    uint64 (rows, columns)), the first earlier float column that holds the same non-zero bits in
    its middle row, else -1 (and -1 for the other columns): where :func:`table_bytes` looks for
    a copy first (a column that repeats another, as a command repeats what was realised)."""
    rows, columns = bits.shape
    same = np.full(columns, -1, dtype=np.int64)
    if rows == 0:
        return same
    r = rows // 2
    for c in range(columns):
        if kinds[c] != 0 or bits[r, c] == _ZERO:
            continue
        for k in range(c):
            if kinds[k] == 0 and bits[r, k] == bits[r, c]:
                same[c] = k
                break
    return same


_COMPILED: dict = {}


def compiled():
    """:func:`table_bytes` compiled by numba (:func:`cueing.compiled.compile_chain_function`: from
    numba's disk cache where it holds it, else compiled into it, a few seconds once), or None
    without numba or when it fails to compile. It takes its arrays as :func:`probe_table` makes
    them (writable, C order): other types would compile again."""
    if "table_bytes" not in _COMPILED:
        from cueing.compiled import compile_chain_function, preload

        table = compile_chain_function(table_bytes)
        try:
            if table is not None:  # numba compiles at the first call: its failures surface here
                args = probe_table()
                preload(table, args)
                table(*args)
        except Exception:  # noqa: BLE001 - a numba release that does not take this code: repr's own path
            table = None
        _COMPILED["table_bytes"] = table
    return _COMPILED["table_bytes"]


def probe_table() -> tuple:
    """Arguments of :func:`table_bytes` of the types every caller passes: a float, an integer and a
    name column of one row, the names ``a`` and ``b``."""
    return (np.zeros((1, 3)), np.array([KIND_FLOAT, KIND_INT, KIND_NAME], dtype=np.int8), np.array([97, 98], dtype=np.uint8),
            np.array([1, 2], dtype=np.int64), POW5, POW5_INV)
