"""Check the combined coverage of ``make coverage``: every module of ibec3_ros at
``--min`` percent of its statements or more, and every ``except`` branch run by a test.

Prints one line per module (statements, missed, percent) and every ``except`` branch no
test reached; exits 1 if a module is below the bar or a branch was never run. A branch
that cannot be reached from a test (e.g. a fallback for a missing C compiler) carries
``# pragma: no cover`` with the reason beside it, and is listed as excluded.
"""

from __future__ import annotations

import argparse
import ast
from pathlib import Path
import sys

import coverage


def except_branches(path: Path) -> list[tuple[int, int, str]]:
    """(line of the ``except``, first line of its body, the handled types) in a file."""
    tree = ast.parse(path.read_text(), str(path))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ExceptHandler):
            kind = ast.unparse(node.type) if node.type is not None else '(bare)'
            out.append((node.lineno, node.body[0].lineno, kind))
    return sorted(out)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--min', type=float, default=90.0, help='percent per module')
    args = parser.parse_args()
    cov = coverage.Coverage()
    cov.load()
    failed = False
    unreached = []
    excluded = []
    print(f'{"module":42s} {"stmts":>6s} {"miss":>5s} {"cover":>7s}')
    for name in sorted(cov.get_data().measured_files()):
        path = Path(name)
        if 'ibec3_ros' not in path.parts or path.suffix != '.py':
            continue
        _, statements, excluded_lines, missing, _ = cov.analysis2(name)
        if not statements:
            continue
        percent = 100.0 * (len(statements) - len(missing)) / len(statements)
        rel = path.relative_to(path.parents[len(path.parts) - path.parts.index('ibec3_ros') - 1])
        flag = '' if percent >= args.min else f'   < {args.min:.0f} %'
        failed |= percent < args.min
        print(f'{str(rel):42s} {len(statements):6d} {len(missing):5d} {percent:6.1f}%{flag}')
        lines = path.read_text().splitlines()
        for line, body, kind in except_branches(path):
            if body in excluded_lines or line in excluded_lines:
                excluded.append(f'{rel}:{line}: {lines[line - 1].strip()}')
            elif body in missing:
                unreached.append(f'{rel}:{line} except {kind}')
    if excluded:
        print('\nexcept branches excluded (pragma: no cover, reason on the line):')
        print('\n'.join(f'  {e}' for e in excluded))
    if unreached:
        print('\nexcept branches no test reached:')
        print('\n'.join(f'  {u}' for u in unreached))
    print(f'\n{"FAIL" if failed or unreached else "OK"}: modules at >= {args.min:.0f} % '
          f'of statements{"" if not failed else " (not all)"}, {len(unreached)} except '
          'branches unreached')
    return 1 if failed or unreached else 0


if __name__ == '__main__':
    sys.exit(main())
