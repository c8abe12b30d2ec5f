"""The NXT firmware's bytecode interpreter, for the programs the virtual brick is sent: a subset.

A program the host downloads (an ``.rxe`` file, as NBC or NXC compile it) is
run here as LEGO's firmware runs it (its ``c_cmd.c``, the public 1.x source):

- the file: a 38-byte header ("MindstormsNXT", format 0x0005 or 0x0006, then eleven
  little-endian words), the dataspace's table of contents (four bytes an
  entry: type, flags, a word), the defaults (static, then dynamic: the dope
  vector array and each array's first contents), the clump records (fire
  count, dependent count, code start), their dependents, and the code, in
  16-bit words;
- an instruction: its first word holds the size in bytes (top four bits; 0xE:
  the size is the next word), a short-form flag (bit 11), a comparison code
  (bits 8-10) and the opcode (bits 0-7); arguments are dataspace indices,
  except where an opcode takes an immediate (jump offsets in words from the
  instruction, SET's value, a syscall's number, an IO map field);
- IO map fields: input port fields 0-5 (type, mode, A/D raw, normalised,
  scaled, invalid), output port fields 0-14 (flags, mode, power, actual speed,
  tacho count, tacho limit, run state, turn ratio, regulation, overload, P, I,
  D, block tacho count, rotation count), reached by GETIN/SETIN/GETOUT/SETOUT;
- mailboxes: 20 queues of five messages each (0-9 the host writes with
  MESSAGE_WRITE, 10-19 a program answers in and the host reads with
  MESSAGE_READ); a write to a full queue drops its oldest message.

Implemented: the scalar and byte-array opcodes (arithmetic, logic, CMP, TST,
INDEX, REPLACE, ARRSIZE, ARRINIT, MOV, SET, FLATTEN, JMP, BRCMP, BRTST,
SYSCALL MessageWrite and MessageRead, STOP, FINCLUMP(IMMED), SUBCALL, SUBRET,
SETIN, SETOUT, GETIN, GETOUT, GETTICK). Arrays of arrays or of clusters,
strings as numbers, mutexes, and every other syscall are not: a program that
uses one stops with :class:`VmError`, as a firmware that cannot run it would
show "File error". How fast it runs is :data:`INSTRUCTIONS_PER_MS`.

Pure code: :class:`Vm` is stepped by its caller, who owns the clock and the IO.
"""

from __future__ import annotations

import struct
from collections import deque
from dataclasses import dataclass, field
from typing import Protocol

# An estimate of the firmware's speed on short scalar instructions (not measured on a brick):
# it interprets bytecode between its modules' 1 ms passes.
INSTRUCTIONS_PER_MS = 20

MAGIC = b"MindstormsNXT\0"
HEADER = struct.Struct("<14s2s11H")
VERSIONS = (b"\x00\x05", b"\x00\x06")  # firmware 1.0x's format, and 1.28's (NBC's default)

# Type codes of the dataspace's table of contents.
TC_VOID, TC_UBYTE, TC_SBYTE, TC_UWORD, TC_SWORD, TC_ULONG, TC_SLONG, TC_ARRAY, TC_CLUSTER, \
    TC_MUTEX = range(10)
SCALAR = {TC_UBYTE: "<B", TC_SBYTE: "<b", TC_UWORD: "<H", TC_SWORD: "<h", TC_ULONG: "<I",
          TC_SLONG: "<i"}
SIGNED = (TC_SBYTE, TC_SWORD, TC_SLONG)
SIZE = {TC_UBYTE: 1, TC_SBYTE: 1, TC_UWORD: 2, TC_SWORD: 2, TC_ULONG: 4, TC_SLONG: 4,
        TC_ARRAY: 2, TC_MUTEX: 4}
ZERO_DEFAULT = 0x01  # a TOC entry's flag: no default in the stream, zero

# Opcodes (the firmware's c_cmd_bytecodes.h numbering).
OP_ADD, OP_SUB, OP_NEG, OP_MUL, OP_DIV, OP_MOD, OP_AND, OP_OR, OP_XOR, OP_NOT = range(10)
OP_CMP, OP_TST = 0x11, 0x12
(OP_INDEX, OP_REPLACE, OP_ARRSIZE, OP_ARRBUILD, OP_ARRSUBSET, OP_ARRINIT, OP_MOV, OP_SET,
 OP_FLATTEN, OP_UNFLATTEN, OP_NUMTOSTRING, OP_STRINGTONUM, OP_STRCAT, OP_STRSUBSET,
 OP_STRTOBYTEARR, OP_BYTEARRTOSTR, OP_JMP, OP_BRCMP, OP_BRTST, OP_SYSCALL, OP_STOP,
 OP_FINCLUMP, OP_FINCLUMPIMMED, OP_ACQUIRE, OP_RELEASE, OP_SUBCALL, OP_SUBRET, OP_SETIN,
 OP_SETOUT, OP_GETIN, OP_GETOUT) = range(0x15, 0x34)
OP_GETTICK = 0x35
SHORT_OPS = (OP_MOV, OP_ACQUIRE, OP_RELEASE, OP_SUBCALL)  # the short form's 3-bit opcode
VARIABLE_SIZE = 0xE
NOT_A_DS_ID = 0xFFFF

# Comparison codes.
LT, GT, LTEQ, GTEQ, EQ, NEQ = range(6)

SYSCALL_MESSAGE_WRITE, SYSCALL_MESSAGE_READ = 26, 27

# Status codes a program or a direct command sees.
NO_ERR = 0x00
STAT_MSG_EMPTY_MAILBOX = 0x40
ERR_INVALID_QUEUE = 0xEE
ERR_INVALID_SIZE = 0xED
QUEUES = 20
MESSAGES_PER_QUEUE = 5
MAX_MESSAGE_SIZE = 59  # bytes, the null that ends it included

OUT_FIELDS = 15  # fields of an output port in the IO map


class VmError(Exception):
    """The program cannot be run: a malformed file or something this interpreter does not do."""


@dataclass(frozen=True)
class Entry:
    """One entry of the dataspace's table of contents."""

    type: int
    flags: int
    data: int  # a scalar's or an array's offset in the dataspace; a cluster's member count


@dataclass(frozen=True)
class Clump:
    fire_count: int
    dependents: tuple[int, ...]
    start: int  # its first instruction, in words of the codespace
    end: int    # one past its last


@dataclass(frozen=True)
class Executable:
    """An ``.rxe`` file, parsed."""

    toc: tuple[Entry, ...]
    static_size: int
    static_defaults: bytes
    dynamic_defaults: bytes
    dope_vector_offset: int
    clumps: tuple[Clump, ...]
    code: tuple[int, ...]

    @classmethod
    def parse(cls, data: bytes) -> "Executable":
        if len(data) < HEADER.size:
            raise VmError("not an NXT executable: too short")
        (magic, version, toc_count, _ds_size, static_size, defaults_size, dynamic_offset,
         _dynamic_size, _mm_head, _mm_tail, dv_offset, clump_count,
         code_count) = HEADER.unpack_from(data)
        if magic != MAGIC or version not in VERSIONS:
            raise VmError("not an NXT executable (format 5 or 6): its header")
        pos = HEADER.size
        toc = tuple(Entry(*struct.unpack_from("<BBH", data, pos + 4 * i))
                    for i in range(toc_count))
        pos += 4 * toc_count
        defaults = data[pos:pos + defaults_size]
        pos += defaults_size
        pos += pos & 1  # the clump records start on a word
        records = [struct.unpack_from("<BBH", data, pos + 4 * i) for i in range(clump_count)]
        pos += 4 * clump_count
        dependents = []
        for _, count, _ in records:
            dependents.append(tuple(data[pos:pos + count]))
            pos += count
        pos += pos & 1
        if len(data) < pos + 2 * code_count:
            raise VmError("not an NXT executable: its code is cut short")
        code = struct.unpack_from(f"<{code_count}H", data, pos)
        starts = [start for _, _, start in records] + [code_count]
        clumps = tuple(Clump(fire, deps, start, min(s for s in starts if s > start))
                       for (fire, _, start), deps in zip(records, dependents))
        return cls(toc, static_size, defaults[:dynamic_offset], defaults[dynamic_offset:],
                   dv_offset, clumps, code)


class Io(Protocol):
    """What a program reaches of the brick: the IO map's port fields, the clock."""

    def get_in(self, port: int, field_id: int) -> int: ...

    def set_in(self, port: int, field_id: int, value: int) -> None: ...

    def get_out(self, port: int, field_id: int) -> int: ...

    def set_out(self, port: int, fields: dict[int, int]) -> None: ...


class Mailboxes:
    """The firmware's message queues, which a program and the host's direct commands share."""

    def __init__(self) -> None:
        self.queues: list[deque[bytes]] = [deque() for _ in range(QUEUES)]

    def write(self, queue: int, message: bytes) -> int:
        """Queue ``message`` (its ending null included); a status code."""
        if not 0 <= queue < QUEUES:
            return ERR_INVALID_QUEUE
        if len(message) > MAX_MESSAGE_SIZE:
            return ERR_INVALID_SIZE
        q = self.queues[queue]
        if len(q) == MESSAGES_PER_QUEUE:
            q.popleft()  # full: the oldest goes, as the firmware does
        q.append(bytes(message))
        return NO_ERR

    def read(self, queue: int, remove: bool) -> tuple[int, bytes]:
        """The oldest message of ``queue`` (a status code, the message)."""
        if not 0 <= queue < QUEUES:
            return ERR_INVALID_QUEUE, b""
        q = self.queues[queue]
        if not q:
            return STAT_MSG_EMPTY_MAILBOX, b""
        return NO_ERR, (q.popleft() if remove else q[0])

    def clear(self) -> None:
        for q in self.queues:
            q.clear()


@dataclass
class _Running:
    clump: int
    pc: int = 0  # in words, from the clump's start


@dataclass
class Vm:
    """One program, loaded and run: :meth:`run` interprets as many instructions as fit."""

    exe: Executable
    io: Io
    mailboxes: Mailboxes
    start_ms: float = 0.0        # the brick's tick when the program started [ms]
    static: bytearray = field(init=False)
    arrays: dict[int, bytearray] = field(init=False)
    queue: deque[_Running] = field(init=False)
    fire_counts: list[int] = field(init=False)
    finished: bool = field(init=False, default=False)
    now_ms: float = field(init=False, default=0.0)  # the brick's tick the program is at [ms]
    _callers: dict[int, _Running] = field(init=False)  # clumps in a SUBCALL, by clump
    _decoded: dict[int, tuple[int, int, list[int], int]] = field(init=False)

    def __post_init__(self) -> None:
        exe = self.exe
        self.static = bytearray(exe.static_size)
        self.arrays, self._callers, self._decoded = {}, {}, {}
        self._load_defaults()
        self.fire_counts = [c.fire_count for c in exe.clumps]
        self.queue = deque(_Running(k) for k, c in enumerate(exe.clumps) if c.fire_count == 0)
        self.now_ms = self.start_ms

    # --- the dataspace ----------------------------------------------------------------------

    def _load_defaults(self) -> None:
        exe = self.exe
        stream = memoryview(exe.static_defaults)
        dyn = exe.dynamic_defaults

        def dope(index: int) -> tuple[int, int, int]:
            at = exe.dope_vector_offset - exe.static_size + 10 * index
            if not 0 <= at <= len(dyn) - 10:
                raise VmError(f"dope vector {index} is not in the file")
            return struct.unpack_from("<HHH", dyn, at)

        pos, k = 0, 0
        while k < len(exe.toc):
            e = exe.toc[k]
            if e.type in SCALAR or e.type == TC_MUTEX:
                size = SIZE[e.type]
                if e.flags & ZERO_DEFAULT:
                    value = b"\0" * size
                else:
                    value, pos = bytes(stream[pos:pos + size]), pos + size
                self.static[e.data:e.data + size] = value
                k += 1
            elif e.type == TC_ARRAY:
                # The array's dope vector index is its default; its contents are the dynamic
                # defaults that dope vector points at.
                self.static[e.data:e.data + 2] = stream[pos:pos + 2]
                pos += 2
                element = exe.toc[k + 1]
                if element.type not in SCALAR:
                    raise VmError("arrays of arrays or of clusters are not run here")
                dv = struct.unpack_from("<H", self.static, e.data)[0]
                if not 0 < dv < dope(0)[2]:
                    raise VmError(f"an array's dope vector {dv} is not in the file")
                offset, elem_size, n = dope(dv)
                start = offset - exe.static_size
                self.arrays[dv] = bytearray(dyn[start:start + elem_size * n])
                k = self._after(k)
            else:  # a cluster's members, or void, follow as entries of their own
                k += 1

    def _after(self, k: int) -> int:
        """The index of the entry after entry ``k`` and everything inside it."""
        e = self.exe.toc[k]
        if e.type == TC_ARRAY:
            return self._after(k + 1)
        if e.type == TC_CLUSTER:
            j = k + 1
            for _ in range(e.data):
                j = self._after(j)
            return j
        return k + 1

    def _entry(self, arg: int) -> Entry:
        if arg >= len(self.exe.toc):
            raise VmError(f"dataspace entry {arg} is not in the file")
        return self.exe.toc[arg]

    def get(self, arg: int) -> int:
        e = self._entry(arg)
        if e.type not in SCALAR:
            raise VmError(f"entry {arg} is not a number")
        return struct.unpack_from(SCALAR[e.type], self.static, e.data)[0]

    def put(self, arg: int, value: int) -> None:
        e = self._entry(arg)
        if e.type not in SCALAR:
            raise VmError(f"entry {arg} is not a number")
        size = SIZE[e.type]
        value &= (1 << (8 * size)) - 1  # the firmware stores the low bytes
        struct.pack_into(SCALAR[e.type].upper(), self.static, e.data, value)

    def _dv(self, arg: int) -> int:
        e = self._entry(arg)
        if e.type != TC_ARRAY:
            raise VmError(f"entry {arg} is not an array")
        return struct.unpack_from("<H", self.static, e.data)[0]

    def array(self, arg: int) -> bytearray:
        """The bytes of array ``arg`` (its elements, little-endian)."""
        return self.arrays[self._dv(arg)]

    def set_array(self, arg: int, data: bytes) -> None:
        self.arrays[self._dv(arg)] = bytearray(data)

    def _elements(self, arg: int) -> list[int]:
        dv, element = self._dv(arg), self.exe.toc[arg + 1]
        size, fmt = SIZE[element.type], SCALAR[element.type]
        data = self.arrays[dv]
        return [struct.unpack_from(fmt, data, i)[0] for i in range(0, len(data), size)]

    def _pack_elements(self, arg: int, values: list[int]) -> None:
        element = self.exe.toc[arg + 1]
        size = SIZE[element.type]
        mask = (1 << (8 * size)) - 1
        self.set_array(arg, b"".join(struct.pack(SCALAR[element.type].upper(), v & mask)
                                     for v in values))

    def _flat(self, arg: int) -> bytes:
        """Entry ``arg`` flattened: its bytes as the firmware lays them out, member by member."""
        e = self._entry(arg)
        if e.type in SCALAR:
            return bytes(self.static[e.data:e.data + SIZE[e.type]])
        if e.type == TC_ARRAY:
            return bytes(self.array(arg))
        if e.type == TC_CLUSTER:
            out, j = b"", arg + 1
            for _ in range(e.data):
                out += self._flat(j)
                j = self._after(j)
            return out
        raise VmError(f"entry {arg} cannot be flattened")

    def _members(self, arg: int) -> list[int]:
        e = self._entry(arg)
        if e.type != TC_CLUSTER:
            raise VmError(f"entry {arg} is not a cluster")
        members, j = [], arg + 1
        for _ in range(e.data):
            members.append(j)
            j = self._after(j)
        return members

    # --- running ------------------------------------------------------------------------------

    def run(self, until_ms: float) -> None:
        """Interpret from where the program is up to the brick's tick ``until_ms``."""
        step_ms = 1.0 / INSTRUCTIONS_PER_MS
        while not self.finished and self.now_ms + step_ms <= until_ms:
            if not self.queue:
                self.finished = True
                return
            running = self.queue[0]
            self._execute(running)
            self.now_ms += step_ms
            if self.queue and self.queue[0] is running:
                self.queue.rotate(-1)  # clumps take turns, an instruction each

    def _execute(self, running: _Running) -> None:
        clump = self.exe.clumps[running.clump]
        at = clump.start + running.pc
        if at >= clump.end:
            raise VmError(f"clump {running.clump} ran past its code")
        decoded = self._decoded.get(at)
        if decoded is None:
            decoded = self._decoded[at] = self._decode(at)
        op, cc, args, n = decoded
        jump = self._op(op, cc, args, running, n)
        if jump is _SUSPENDED or jump is _DONE:
            return
        running.pc = running.pc + (jump if jump is not None else n)

    def _decode(self, at: int) -> tuple[int, int, list[int], int]:
        """The instruction at word ``at``: opcode, comparison code, arguments, size in words."""
        code = self.exe.code
        word = code[at]
        size = word >> 12
        if size == VARIABLE_SIZE:
            size = code[at + 1]
        if size < 2 or size & 1:
            raise VmError(f"a malformed instruction at word {at}")
        n = size // 2
        words = code[at:at + n]
        if not word & 0x0800:
            return word & 0xFF, (word >> 8) & 0x7, list(words[1:]), n
        short = (word >> 8) & 0x7  # the short form: a 3-bit opcode, an argument in the low byte
        if short >= len(SHORT_OPS):
            raise VmError(f"an unknown short instruction at word {at}")
        if n == 1:
            return SHORT_OPS[short], 0, [word & 0xFF], n
        offset = word & 0xFF
        offset -= 0x100 if offset & 0x80 else 0  # the first argument, relative to the second
        return SHORT_OPS[short], 0, [(words[1] + offset) & 0xFFFF] + list(words[1:]), n

    def _op(self, op: int, cc: int, a: list[int], running: _Running,
            n: int) -> int | None | object:
        """Run one instruction; a jump in words (None: the next one), or a scheduling marker."""
        if op in _BINARY:
            x, y = self.get(a[1]), self.get(a[2])
            self.put(a[0], _binary(op, x, y, self._entry(a[1]).type,
                                   self._entry(a[2]).type))
        elif op in (OP_NEG, OP_NOT):
            x = self.get(a[1])
            self.put(a[0], -x if op == OP_NEG else int(not x))
        elif op == OP_TST:
            t = self._entry(a[1]).type
            self.put(a[0], int(_compare(cc, *_numbers(self.get(a[1]), 0, t, t))))
        elif op == OP_CMP:
            self.put(a[0], int(self._test(cc, a[1], a[2])))
        elif op == OP_MOV:
            self._move(a[0], a[1])
        elif op == OP_SET:
            self.put(a[0], a[1])
        elif op == OP_JMP:
            return _signed(a[0])
        elif op == OP_BRTST:
            if _compare(cc, _slong(self.get(a[1])), 0):
                return _signed(a[0])
        elif op == OP_BRCMP:
            if self._test(cc, a[1], a[2]):
                return _signed(a[0])
        elif op == OP_INDEX:
            elements = self._elements(a[1])
            i = self.get(a[2]) if a[2] != NOT_A_DS_ID else 0
            if i >= len(elements):
                raise VmError("INDEX out of the array's range")
            self.put(a[0], elements[i])
        elif op == OP_REPLACE:
            elements = self._elements(a[1])
            i = self.get(a[2]) if a[2] != NOT_A_DS_ID else 0
            new = self._elements(a[3]) if self._entry(a[3]).type == TC_ARRAY else [self.get(a[3])]
            for j, v in enumerate(new):
                if i + j < len(elements):
                    elements[i + j] = v
            self._pack_elements(a[0], elements)
        elif op == OP_ARRSIZE:
            self.put(a[0], len(self._elements(a[1])))
        elif op == OP_ARRINIT:
            n = self.get(a[2]) if a[2] != NOT_A_DS_ID else 0
            self._pack_elements(a[0], [self.get(a[1])] * n)
        elif op == OP_FLATTEN:
            self.set_array(a[0], self._flat(a[1]) + b"\0")
        elif op == OP_SYSCALL:
            self._syscall(a[0], self._members(a[1]))
        elif op == OP_GETTICK:
            self.put(a[0], int(self.now_ms))
        elif op == OP_GETIN:
            self.put(a[0], self.io.get_in(self.get(a[1]), a[2]))
        elif op == OP_SETIN:
            self.io.set_in(self.get(a[1]), a[2], self.get(a[0]))
        elif op == OP_GETOUT:
            self.put(a[0], self.io.get_out(self.get(a[1]), a[2]))
        elif op == OP_SETOUT:
            ports = self._elements(a[1]) if self._entry(a[1]).type == TC_ARRAY else [self.get(a[1])]
            fields = {a[j]: self.get(a[j + 1]) for j in range(2, len(a) - 1, 2)}
            if any(f >= OUT_FIELDS for f in fields):
                raise VmError("SETOUT of a field the output module does not have")
            for port in ports:
                if 0 <= port < 3:
                    self.io.set_out(port, fields)
        elif op == OP_SUBCALL:
            callee = a[0]
            self.put(a[1], running.clump)
            self.queue.popleft()
            running.pc += n  # the caller goes on after the call when it is back
            self._callers[running.clump] = running
            self.queue.append(_Running(callee))
            return _SUSPENDED
        elif op == OP_SUBRET:
            caller = self.get(a[0])
            self.queue.popleft()
            self.queue.append(self._callers.pop(caller))
            return _DONE
        elif op in (OP_FINCLUMP, OP_FINCLUMPIMMED):
            self.queue.popleft()
            clump = self.exe.clumps[running.clump]
            if op == OP_FINCLUMPIMMED:
                self._fire(a[0])
            else:
                first, last = _signed(a[0]), _signed(a[1])
                if first >= 0:
                    for i in range(first, last + 1):
                        self._fire(clump.dependents[i])
            return _DONE
        elif op == OP_STOP:
            if a[0] == NOT_A_DS_ID or self.get(a[0]) > 0:
                self.finished = True
                self.queue.clear()
                return _DONE
        else:
            raise VmError(f"opcode 0x{op:02x} is not run by this interpreter")
        return None

    def _test(self, cc: int, x: int, y: int) -> bool:
        """Comparison ``cc`` of entries ``x`` and ``y``: two numbers, or two byte strings
        (element by element, then by length, as the firmware compares aggregates)."""
        tx, ty = self._entry(x).type, self._entry(y).type
        if tx in SCALAR and ty in SCALAR:
            return _compare(cc, *_numbers(self.get(x), self.get(y), tx, ty))
        if tx == ty == TC_ARRAY and self._entry(x + 1).type == self._entry(y + 1).type == TC_UBYTE:
            return _compare(cc, bytes(self.array(x)), bytes(self.array(y)))
        raise VmError("a comparison of aggregates other than byte strings")

    def _fire(self, clump: int) -> None:
        self.fire_counts[clump] -= 1
        if self.fire_counts[clump] <= 0:
            self.fire_counts[clump] = self.exe.clumps[clump].fire_count
            self.queue.append(_Running(clump))

    def _move(self, dst: int, src: int) -> None:
        d, s = self._entry(dst), self._entry(src)
        if d.type in SCALAR and s.type in SCALAR:
            self.put(dst, self.get(src))
        elif d.type == TC_ARRAY and s.type == TC_ARRAY:
            self._pack_elements(dst, self._elements(src))
        elif d.type == TC_CLUSTER and s.type == TC_CLUSTER:
            for x, y in zip(self._members(dst), self._members(src)):
                self._move(x, y)
        else:
            raise VmError("MOV between a number and an aggregate")

    def _syscall(self, number: int, args: list[int]) -> None:
        if number == SYSCALL_MESSAGE_WRITE:  # Result, QueueID, Message
            result, queue, message = args
            self.put(result, self.mailboxes.write(self.get(queue), bytes(self.array(message))))
        elif number == SYSCALL_MESSAGE_READ:  # Result, QueueID, Remove, Message
            result, queue, remove, message = args
            status, data = self.mailboxes.read(self.get(queue), bool(self.get(remove)))
            if status == NO_ERR:
                self.set_array(message, data)
            self.put(result, status)
        else:
            raise VmError(f"syscall {number} is not run by this interpreter")


_SUSPENDED, _DONE = object(), object()
_BINARY = (OP_ADD, OP_SUB, OP_MUL, OP_DIV, OP_MOD, OP_AND, OP_OR, OP_XOR)


def _signed(word: int) -> int:
    return word - 0x10000 if word & 0x8000 else word


def _ulong(value: int) -> int:
    """A number as the firmware's 32-bit register holds it (a signed one sign-extended)."""
    return value & 0xFFFFFFFF


def _slong(value: int) -> int:
    value &= 0xFFFFFFFF
    return value - (1 << 32) if value & 0x80000000 else value


def _compare(cc: int, x: object, y: object) -> bool:
    """The comparison ``cc`` of two numbers (as :func:`_numbers` reads them) or byte strings."""
    if cc == LT:
        return x < y  # type: ignore[operator]
    if cc == GT:
        return x > y  # type: ignore[operator]
    if cc == LTEQ:
        return x <= y  # type: ignore[operator]
    if cc == GTEQ:
        return x >= y  # type: ignore[operator]
    if cc == EQ:
        return x == y
    if cc == NEQ:
        return x != y
    raise VmError(f"comparison code {cc}")


def _numbers(x: int, y: int, tx: int, ty: int) -> tuple[int, int]:
    """Two operands as the firmware compares and divides them: signed only if both types are."""
    if tx in SIGNED and ty in SIGNED:
        return _slong(x), _slong(y)
    return _ulong(x), _ulong(y)


def _binary(op: int, x: int, y: int, tx: int, ty: int) -> int:
    """The firmware's arithmetic on two numbers of types ``tx``, ``ty``, in 32 bits (the
    destination keeps its low bytes); C's division, truncating, and x / 0 = 0, x % 0 = x."""
    if op == OP_ADD:
        return x + y
    if op == OP_SUB:
        return x - y
    if op == OP_MUL:
        return x * y
    if op in (OP_DIV, OP_MOD):
        a, b = _numbers(x, y, tx, ty)
        if b == 0:
            return 0 if op == OP_DIV else x
        q = abs(a) // abs(b)
        q = q if (a >= 0) == (b >= 0) else -q
        return q if op == OP_DIV else a - b * q
    if op == OP_AND:
        return x & y
    if op == OP_OR:
        return x | y
    return x ^ y
