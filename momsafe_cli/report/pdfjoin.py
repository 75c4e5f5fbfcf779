"""Join single-page PDFs written by matplotlib's PDF backend into one document.

The report renders each page on its own (in parallel, and reuses a page whose inputs did not
change), so the pages arrive as separate PDF files.  matplotlib writes a plain PDF 1.4 file:
numbered objects in sequence, one classic ``xref`` table, a trailer naming the catalog (whose
``/Pages`` tree holds the page) and the info dictionary; no object streams, no incremental
updates.  Joining such files only needs their objects renumbered: each page keeps its own
resources (fonts, graphics states), the per-file catalogs, page trees and info dictionaries
are replaced by one of each.

This is deliberately not a general PDF library: :func:`split_objects` refuses anything that is
not laid out as above (``PdfJoinError``), so a change of matplotlib's writer fails loudly
rather than producing a broken report.
"""

from __future__ import annotations

import re

from momsafe_cli.errors import MomsafeError

_OBJ = re.compile(rb"(\d+) 0 obj\n")
_REF = re.compile(rb"(\d+) 0 R\b")
_TRAILER = re.compile(rb"trailer\n<<(.*?)>>\nstartxref\n(\d+)\n%%EOF\n?$", re.DOTALL)


class PdfJoinError(MomsafeError, RuntimeError):
    """A page file is not the simple PDF layout matplotlib writes."""


def _ref(trailer: bytes, key: bytes) -> int:
    m = re.search(rb"/" + key + rb" (\d+) 0 R", trailer)
    if m is None:
        raise PdfJoinError(f"page PDF trailer has no /{key.decode()}")
    return int(m.group(1))


def split_objects(pdf: bytes) -> tuple[dict[int, bytes], int, int]:
    """The objects of one PDF file (number -> body between ``N 0 obj`` and ``endobj``), the
    catalog's and the info dictionary's numbers."""
    m = _TRAILER.search(pdf)
    if m is None or not pdf.startswith(b"%PDF-"):
        raise PdfJoinError("not a single-section PDF file with a classic trailer")
    trailer, startxref = m.group(1), int(m.group(2))
    table = pdf[startxref:m.start()]
    head = re.match(rb"xref\n0 (\d+)\n", table)
    if head is None:
        raise PdfJoinError("no classic xref table at startxref")
    entries = table[head.end():].split(b"\n")
    offsets = {}
    for i, e in enumerate(entries[:int(head.group(1))]):
        fields = e.split()
        if len(fields) == 3 and fields[2] == b"n":
            offsets[i] = int(fields[0])
    order = sorted(offsets.items(), key=lambda kv: kv[1])
    objects = {}
    for k, (num, off) in enumerate(order):
        end = order[k + 1][1] if k + 1 < len(order) else startxref
        chunk = pdf[off:end]
        om = _OBJ.match(chunk)
        if om is None or int(om.group(1)) != num or not chunk.rstrip().endswith(b"endobj"):
            raise PdfJoinError(f"object {num} is not where the xref table says")
        objects[num] = chunk[om.end():chunk.rstrip().rfind(b"endobj")]
    return objects, _ref(trailer, b"Root"), _ref(trailer, b"Info")


def _renumber(body: bytes, mapping: dict[int, int]) -> bytes:
    """Rewrite the ``N 0 R`` references of an object body; stream data is left untouched."""
    cut = body.find(b"\nstream\n")
    head, tail = (body, b"") if cut < 0 else (body[:cut], body[cut:])

    def sub(m):
        old = int(m.group(1))
        if old not in mapping:
            raise PdfJoinError(f"reference to object {old}, which the page file lacks")
        return b"%d 0 R" % mapping[old]

    return _REF.sub(sub, head) + tail


def _text(s: str) -> bytes:
    """A PDF text string: a literal when ASCII, else UTF-16BE with its byte-order mark."""
    if s.isascii():
        return b"(" + s.replace("\\", "\\\\").replace("(", "\\(").replace(")", "\\)") \
            .encode("ascii") + b")"
    return b"<FEFF" + s.encode("utf-16-be").hex().upper().encode("ascii") + b">"


def join_pdfs(pages: list[bytes], info: dict) -> bytes:
    """One PDF of every single-page PDF in ``pages`` (in order), with the info dictionary
    ``info`` (``Title``, ``Author``, ... as str).  The result depends only on the inputs."""
    out = [b"%PDF-1.4\n%\xac\xdc \xab\xba\n"]
    offsets: dict[int, int] = {}
    size = len(out[0])

    def emit(num: int, body: bytes) -> None:
        nonlocal size
        offsets[num] = size
        chunk = b"%d 0 obj\n" % num + body + b"endobj\n"
        out.append(chunk)
        size += len(chunk)

    catalog, tree, info_num = 1, 2, 3
    next_num = 4
    kids = []
    for pdf in pages:
        objects, root, old_info = split_objects(pdf)
        root_body = objects.pop(root)
        objects.pop(old_info, None)
        tm = re.search(rb"/Pages (\d+) 0 R", root_body)
        if tm is None:
            raise PdfJoinError("page PDF catalog has no /Pages")
        old_tree = int(tm.group(1))
        tree_body = objects.pop(old_tree)
        km = re.search(rb"/Kids \[ ?(\d+) 0 R ?\]", tree_body)
        if km is None:
            raise PdfJoinError("page PDF is not exactly one page")
        mapping = {old_tree: tree}
        for old in sorted(objects):
            mapping[old] = next_num
            next_num += 1
        kids.append(b"%d 0 R" % mapping[int(km.group(1))])
        for old in sorted(objects):
            emit(mapping[old], _renumber(objects[old], mapping))
    emit(catalog, b"<< /Type /Catalog /Pages %d 0 R >>\n" % tree)
    emit(tree, b"<< /Type /Pages /Kids [ " + b" ".join(kids) + b" ] /Count %d >>\n" % len(kids))
    for key in info:
        if not re.fullmatch(r"[A-Za-z]+", key):
            raise PdfJoinError(f"not an info dictionary key: {key!r}")
    emit(info_num, b"<< " + b" ".join(b"/" + k.encode() + b" " + _text(str(v))
                                     for k, v in info.items()) + b" >>\n")
    xref = [b"xref\n0 %d\n" % next_num, b"0000000000 65535 f \n"]
    xref += [b"%010d 00000 n \n" % offsets[i] for i in range(1, next_num)]
    trailer = b"<< /Size %d /Root %d 0 R /Info %d 0 R >>" % (next_num, catalog, info_num)
    out += xref + [b"trailer\n", trailer, b"\nstartxref\n%d\n%%%%EOF\n" % size]
    return b"".join(out)
