from embank.cli import main

raise SystemExit(main())
