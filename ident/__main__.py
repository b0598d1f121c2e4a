from ident.cli import main

raise SystemExit(main())
