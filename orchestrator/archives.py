"""Reading the user's archives and XML files without trusting them: the SSP and FMU zip files, their XML.

An archive given on the command line may be hostile or broken: members
named ``../x`` or ``/etc/x`` (zip slip), the same name twice (which of two
``SystemStructure.ssd`` would a reader take?), a few kB that inflate to
gigabytes, a FIFO or ``/dev/zero`` instead of a file.  Everything here
refuses such input with :class:`~orchestrator.errors.UserError`, one line
naming the user's file and the member; nothing is written outside the
extraction directory, and only the members asked for are extracted.

XML is parsed with one explicitly configured lxml parser (:func:`parse_xml`):
no DTD loaded, no entity resolved, no network access, no huge-tree mode,
and a document with a ``DOCTYPE`` is refused, so neither an external entity
(``<!ENTITY x SYSTEM "file:///etc/passwd">``) nor an entity expansion bomb
reaches the project's code or fmpy's.
"""

from __future__ import annotations

import os
import posixpath
import stat
import zipfile

from .errors import UserError

#: Largest member that is extracted (uncompressed bytes): the FMUs of this project are 1-5 MB.
MAX_MEMBER_BYTES = 256 * 2**20
#: Most bytes extracted from one archive altogether.
MAX_TOTAL_BYTES = 1024 * 2**20
#: Highest compression ratio of a member larger than :data:`RATIO_FLOOR_BYTES`: deflate reaches about 1000
#: on zeros (a zip bomb), the project's XML and shared libraries 3-30.
MAX_RATIO = 200
RATIO_FLOOR_BYTES = 2**20
#: Most members an archive may list.
MAX_MEMBERS = 20_000
#: Largest XML file parsed (bytes).
MAX_XML_BYTES = 64 * 2**20


def regular_file(path: str, what: str) -> str:
    """``path`` if it is an existing regular file (symbolic links followed), else a :class:`UserError`.

    A FIFO would block the reader forever and ``/dev/zero`` never ends: both are refused before opening.
    """
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise UserError(f"{path}: no such {what}") from None
    except OSError as exc:
        raise UserError(f"{path}: cannot read the {what}: {exc.strerror or exc}") from None
    if stat.S_ISDIR(mode):
        raise UserError(f"{path}: is a directory, expected a {what}")
    if not stat.S_ISREG(mode):
        raise UserError(f"{path}: is not a regular file (a FIFO, socket or device), expected a {what}")
    return path


def member_problem(name: str) -> str | None:
    """Why an archive member name is refused, or None: absolute, ``..``, a drive or a backslash."""
    if not name or "\x00" in name:
        return "an empty name or a NUL character"
    if "\\" in name:
        return "a backslash (zip names use forward slashes)"
    if name.startswith("/") or (len(name) > 1 and name[1] == ":"):
        return "an absolute path"
    if ".." in name.split("/"):
        return "a '..' component that leaves the archive"
    return None


def open_archive(path: str, what: str) -> zipfile.ZipFile:
    """The zip archive at ``path``, its member names checked; :class:`UserError` for anything else.

    Checks: a regular file, a zip archive, at most :data:`MAX_MEMBERS` members, every name safe
    (:func:`member_problem`), no name listed twice.
    """
    regular_file(path, what)
    try:
        archive = zipfile.ZipFile(path)
    except zipfile.BadZipFile as exc:
        raise UserError(f"{path}: not an {what} (zip) archive: {exc}") from None
    except OSError as exc:
        raise UserError(f"{path}: cannot read the {what}: {exc.strerror or exc}") from None
    try:
        infos = archive.infolist()
        if len(infos) > MAX_MEMBERS:
            raise UserError(f"{path}: {len(infos)} archive members; a {what} may have at most {MAX_MEMBERS}")
        seen = set()
        for info in infos:
            problem = member_problem(info.filename)
            if problem:
                raise UserError(f"{path}: archive member {info.filename!r} has {problem}; refused")
            key = info.filename.rstrip("/")
            if key in seen:
                raise UserError(f"{path}: archive member {info.filename!r} is listed twice; refused")
            seen.add(key)
    except BaseException:
        archive.close()
        raise
    return archive


def _check_size(path: str, info: zipfile.ZipInfo, total: int) -> None:
    if info.file_size > MAX_MEMBER_BYTES:
        raise UserError(f"{path}: archive member {info.filename!r} is {info.file_size:,} bytes uncompressed; "
                        f"at most {MAX_MEMBER_BYTES:,} are allowed")
    if info.file_size > RATIO_FLOOR_BYTES and info.file_size > MAX_RATIO * max(1, info.compress_size):
        raise UserError(f"{path}: archive member {info.filename!r} inflates {info.compress_size:,} bytes to "
                        f"{info.file_size:,} (ratio over {MAX_RATIO}: a zip bomb?); refused")
    if total + info.file_size > MAX_TOTAL_BYTES:
        raise UserError(f"{path}: the members to extract exceed {MAX_TOTAL_BYTES:,} bytes uncompressed; refused")


def extract_members(archive: zipfile.ZipFile, path: str, names, directory: str) -> list[str]:
    """Extract the members ``names`` (those present; directories skipped) of ``archive`` into ``directory``.

    Each member is checked against the size and ratio limits before it is read and counted while it is
    copied (a header may lie); a member that fails its CRC is refused.  Returns the names extracted.
    """
    total = 0
    done = []
    by_name = {info.filename: info for info in archive.infolist()}
    root = os.path.realpath(directory)
    for name in names:
        info = by_name.get(name)
        if info is None or info.is_dir():
            continue
        _check_size(path, info, total)
        target = os.path.realpath(os.path.join(directory, *name.split("/")))
        if os.path.commonpath([root, target]) != root:  # member_problem excludes it; belt and braces
            raise UserError(f"{path}: archive member {name!r} would be written outside the extraction directory")
        os.makedirs(os.path.dirname(target), exist_ok=True)
        written = 0
        try:
            with archive.open(info) as source, open(target, "wb") as sink:
                while True:
                    chunk = source.read(1 << 20)
                    if not chunk:
                        break
                    written += len(chunk)
                    if written > info.file_size or written > MAX_MEMBER_BYTES:
                        raise UserError(f"{path}: archive member {name!r} inflates past its declared size; refused")
                    sink.write(chunk)
        except zipfile.BadZipFile as exc:
            raise UserError(f"{path}: corrupt archive member {name!r}: {exc}") from None
        except (OSError, EOFError) as exc:
            raise UserError(f"{path}: cannot extract archive member {name!r}: {exc}") from None
        mode = (info.external_attr >> 16) & 0o777
        if mode & 0o111:  # keep the executable bit of shared libraries and scripts, nothing else
            os.chmod(target, 0o755)
        total += written
        done.append(name)
    return done


def check_archive(path: str, what: str) -> None:
    """Every member of the archive at ``path`` within the limits (names, sizes, ratio), nothing extracted:
    for archives handed on to code that reads them itself (fmpy's validation)."""
    with open_archive(path, what) as archive:
        total = 0
        for info in archive.infolist():
            _check_size(path, info, total)
            total += info.file_size


def extract_all(path: str, directory: str, what: str) -> str:
    """Every member of the archive at ``path`` into ``directory`` (an FMU: all of it is the FMU), checked."""
    with open_archive(path, what) as archive:
        extract_members(archive, path, [i.filename for i in archive.infolist()], directory)
    return directory


def xml_parser():
    """The lxml parser of every XML file the project reads from the user: no DTD, no entities, no network."""
    from lxml import etree

    return etree.XMLParser(resolve_entities=False, no_network=True, load_dtd=False, dtd_validation=False,
                           huge_tree=False, collect_ids=False)


def parse_xml(path: str, what: str):
    """The root element of the XML file ``path``, parsed with :func:`xml_parser`; :class:`UserError` otherwise.

    Refused: a file that is not regular, larger than :data:`MAX_XML_BYTES`, not well-formed, or with a
    ``DOCTYPE`` (no SSP or FMI file needs one; it is how entities get in).
    """
    from lxml import etree

    regular_file(path, what)
    size = os.path.getsize(path)
    if size > MAX_XML_BYTES:
        raise UserError(f"{path}: {what} is {size:,} bytes; at most {MAX_XML_BYTES:,} are read")
    try:
        tree = etree.parse(path, xml_parser())
    except OSError as exc:
        raise UserError(f"{path}: cannot read {what}: {exc}") from None
    except etree.XMLSyntaxError as exc:
        raise UserError(f"{path}: {what} is not well-formed XML: {exc}") from None
    if tree.docinfo.doctype:
        raise UserError(f"{path}: {what} has a DOCTYPE declaration; DTDs and entities are not allowed")
    return tree.getroot()


def inside(root: str, relative: str) -> bool:
    """Does ``relative`` (a path from an SSD, ``/``-separated) stay inside the directory ``root``?"""
    if not relative or relative.startswith("/") or "\\" in relative or (len(relative) > 1 and relative[1] == ":"):
        return False
    normal = posixpath.normpath(relative)
    return normal != ".." and not normal.startswith("../")


def read_fmu(path: str, directory: str):
    """fmpy's model description of the FMU at ``path``, unzipped into ``directory`` (checked as above).

    The model description is parsed with :func:`parse_xml` first, so fmpy's own parser never sees a
    DTD; fmpy's errors (a missing or broken ``modelDescription.xml``) become one line naming ``path``.
    """
    from fmpy import read_model_description

    extract_all(path, directory, "FMU")
    description = os.path.join(directory, "modelDescription.xml")
    if not os.path.isfile(description):
        raise UserError(f"{path}: not an FMU: the archive has no modelDescription.xml at its root")
    try:
        parse_xml(description, "FMU model description")
    except UserError as exc:  # named after the user's FMU, not the unzipped copy
        raise UserError(str(exc).replace(os.path.normpath(directory), os.path.normpath(path))) from None
    try:
        return read_model_description(directory, validate=False)
    except Exception as exc:  # fmpy raises plain exceptions for broken model descriptions
        detail = str(exc).strip().splitlines()
        raise UserError(f"{path}: cannot read its modelDescription.xml: {detail[0] if detail else exc}") from None
