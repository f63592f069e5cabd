from sdt_sym.cli import main

if __name__ == "__main__":        # not again in worker processes that re-import the main module
    raise SystemExit(main())
