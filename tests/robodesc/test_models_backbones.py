import pytest
import torch

from robodesc.constants import BATCH_JOINTS, BATCH_REGIONS, BATCH_TOKENS
from robodesc.data.regions import EfficientNetLite0Regions
from robodesc.data.vocab import Vocabulary
from robodesc.models.backbones import SmallCNN
from robodesc.models.captioner import CaptionerConfig, CaptionerModel

torch.set_num_threads(1)


def test_small_cnn_gives_25_regions_per_image():
    cnn = SmallCNN()
    out = cnn(torch.rand(3, 3, 128, 128))
    assert out.shape == (3, 25, 256)
    # ~390k parameters at the default widths (32, 64, 128, 256), as the module docstring says
    assert 380_000 < sum(p.numel() for p in cnn.parameters()) < 400_000
    # region order is row-major over the 5x5 grid: changing the top-left corner changes region 0 most
    x = torch.rand(1, 3, 128, 128)
    y = x.clone()
    y[..., :20, :20] = 1.0 - y[..., :20, :20]
    diff = (cnn(x) - cnn(y)).abs().sum(-1)[0]
    assert diff.argmax().item() == 0


@pytest.fixture(scope="module")
def effnet():
    return EfficientNetLite0Regions()


def test_efficientnet_is_frozen_and_gives_25x1280(effnet):
    assert all(not p.requires_grad for p in effnet.parameters())
    effnet.train()
    assert not any(m.training for m in effnet.modules())
    images = torch.randint(0, 256, (3, 128, 128, 3), dtype=torch.uint8)  # HWC uint8, like decoded video
    feats = effnet.extract(images, batch_size=2)
    assert feats.shape == (3, 25, 1280) and feats.dtype == torch.float32
    # same result from float NCHW in [0, 1], and deterministic
    again = effnet.extract(images.permute(0, 3, 1, 2).float() / 255.0)
    torch.testing.assert_close(again, feats, rtol=0, atol=1e-5)
    assert (feats >= -1e-6).all()  # ReLU6 head: features are in [0, 6]
    assert feats.std() > 0.01


def test_efficientnet_regions_feed_the_captioner(effnet):
    torch.manual_seed(0)
    vocab = Vocabulary.build(["the left robot took the red mug"])
    config = CaptionerConfig(n_joint_steps=8, vocab_size=len(vocab), hidden=32, embed_dim=16, grounded=False)
    frames = torch.rand(2, 2, 3, 128, 128)  # (B, start/end, 3, H, W)
    regions = effnet.extract(frames.flatten(0, 1)).view(2, config.n_regions, config.feature_dim)
    batch = {
        BATCH_REGIONS: regions,
        BATCH_JOINTS: torch.randn(2, 8, 14),
        BATCH_TOKENS: torch.tensor([vocab.encode("the left robot took the red mug", 27)] * 2),
    }
    model = CaptionerModel(config, vocab)
    loss, _ = model(batch)
    loss.backward()
    assert torch.isfinite(loss)
    assert len(model.eval().generate(batch, strategy="beam")) == 2


def test_efficientnet_traced_extract_equals_the_eager_network(effnet):
    images = torch.randint(0, 256, (10, 3, 128, 128), dtype=torch.uint8)
    fast = effnet.extract(images, batch_size=4)  # the traced, frozen module; batches of 4, 4 and 2
    with torch.no_grad():
        eager = effnet(images.float() / 255.0)
    assert fast.shape == eager.shape == (10, 25, 1280)
    # equal to float32 rounding: far below the float16 step (~0.004 near 6) the cache stores them at
    torch.testing.assert_close(fast, eager, rtol=0, atol=2e-4)
    assert (fast.half() != eager.half()).float().mean() < 0.01
    # the traced module is kept out of the module tree: no new state, nothing for .to() or a checkpoint
    assert not any("_traced" in k for k in [*dict(effnet.named_modules()), *effnet.state_dict()])


def test_efficientnet_bad_inputs(effnet):
    with pytest.raises(ValueError, match="multiple of 32"):
        EfficientNetLite0Regions(image_size=150)
    with pytest.raises(ValueError, match="3 colour channels"):
        effnet.extract(torch.rand(2, 4, 32, 32))


def test_efficientnet_weights_are_imagenet(effnet):
    # matplotlib ships a photo of Grace Hopper in uniform; ImageNet class 652 is "military uniform".
    matplotlib = pytest.importorskip("matplotlib")
    from pathlib import Path

    from PIL import Image

    path = Path(matplotlib.get_data_path()) / "sample_data" / "grace_hopper.jpg"
    if not path.exists():
        pytest.skip("matplotlib sample data not installed")
    image = torch.tensor(
        list(Image.open(path).convert("RGB").resize((160, 160)).getdata()), dtype=torch.uint8
    )
    x = image.view(1, 160, 160, 3).permute(0, 3, 1, 2).float() / 255.0
    with torch.no_grad():
        logits = effnet.net((x - effnet.mean) / effnet.std)  # (1, 1000)
    assert logits.argmax().item() == 652
