# A tiny test runner for the MicroPython VM (it has no unittest).
#
#   micropython tools/mptest.py firmware/tests/test_fw_frame.py [...]
#
# Imports each file, runs every function whose name starts with "test_",
# and ends with a line "N passed, N failed".  Exit status 1 if any failed.

import gc
import sys

try:
    import io
except ImportError:
    io = None


def _dirname(path):
    i = path.rfind("/")
    return path[:i] if i >= 0 else "."


def _modname(path):
    name = path[path.rfind("/") + 1 :]
    return name[:-3] if name.endswith(".py") else name


def run_file(path):
    folder = _dirname(path)
    fw = _dirname(folder)
    for p in (fw, fw + "/sim", folder):
        if p not in sys.path:
            sys.path.insert(0, p)
    mod = __import__(_modname(path))
    passed = failed = 0
    names = sorted(n for n in dir(mod) if n.startswith("test_"))
    for name in names:
        fn = getattr(mod, name)
        # each test starts on a heap swept of the last one's garbage: without it a test
        # rig's one large buffer failed (MemoryError) after a long test, depending on
        # nothing more than the checkout's path length (how the heap happened to fill)
        gc.collect()
        try:
            fn()
        except Exception as e:  # report and go on
            failed += 1
            print("FAIL %s::%s: %s: %s" % (path, name, type(e).__name__, e))
            sys.print_exception(e) if hasattr(sys, "print_exception") else None
        else:
            passed += 1
            print("ok   %s::%s" % (path, name))
    return passed, failed


def main(argv):
    if not argv:
        print("usage: micropython tools/mptest.py TEST_FILE.py [...]")
        return 2
    total_p = total_f = 0
    for path in argv:
        p, f = run_file(path)
        total_p += p
        total_f += f
    print("%d passed, %d failed" % (total_p, total_f))
    return 1 if total_f or not total_p else 0


sys.exit(main(sys.argv[1:]))
