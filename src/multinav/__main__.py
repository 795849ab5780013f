from multinav.cli import main

raise SystemExit(main())
