from flappy.cli import main

raise SystemExit(main())
